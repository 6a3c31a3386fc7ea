"""Corrupted copies of a valid file, shared by the fuzzing tests (``from tests.fuzzing import corrupted``)."""

import numpy as np


def corrupted(data, trials, seed, truncate_every=3, span=None, flip_bits=False):
    """Yield ``(trial, bytes)``: ``trials`` damaged copies of ``data``, reproducible from ``seed``.

    Trial ``i`` is a truncation at a random length when ``i % truncate_every == 0``, else a copy
    with 1 to 3 damaged bytes among the first ``span`` (default: anywhere): each byte gets one
    random bit flipped (``flip_bits``) or is replaced by a random byte.
    """
    rng = np.random.default_rng(seed)
    for trial in range(trials):
        b = bytearray(data)
        if trial % truncate_every == 0:
            b = b[: rng.integers(0, len(b))]
        else:
            for _ in range(rng.integers(1, 4)):
                i = int(rng.integers(0, len(b) if span is None else min(span, len(b))))
                if flip_bits:
                    b[i] ^= 1 << int(rng.integers(0, 8))
                else:
                    b[i] = int(rng.integers(0, 256))
        yield trial, bytes(b)


def read_corrupted(path, data, read, error, trials, seed, **damage):
    """Write the copies of :func:`corrupted` (``damage``: its keyword arguments) to ``path`` one
    after the other and read each with ``read(path)``.

    Yields ``(trial, result)``; ``result`` is None where ``read`` raised ``error``, whose message
    must be one line naming ``path``. Any other exception propagates (the test fails).
    """
    for trial, b in corrupted(data, trials, seed, **damage):
        path.write_bytes(b)
        try:
            result = read(path)
        except error as exc:
            assert str(path) in str(exc) and "\n" not in str(exc), exc
            result = None
        yield trial, result
