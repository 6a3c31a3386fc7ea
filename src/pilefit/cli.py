"""The ``pilefit`` console command.

Each subcommand lives in its own module under :mod:`pilefit.commands` and exposes
``register(subparsers)``, which adds an ``argparse`` sub-parser whose ``func`` default
takes the parsed arguments and returns an exit code. Subcommands are thin layers over
the library: they parse, call, print.
"""

from __future__ import annotations

import argparse
import importlib
import io
import os
import pkgutil
import re
import sys

from . import __version__, commands

__all__ = ["main", "build_parser", "plain_text", "one_line"]


def build_parser():
    parser = argparse.ArgumentParser(
        prog="pilefit",
        description="Fit, inspect, render and brush the pile-fabric SVBRDF of Velinov & Hullin 2016.",
    )
    parser.add_argument("--version", action="version", version=f"pilefit {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue
        module = importlib.import_module(f"{commands.__name__}.{info.name}")
        before = set(sub.choices)
        module.register(sub)
        for name in set(sub.choices) - before:  # a command without a description: its module's docstring
            sub.choices[name].description = sub.choices[name].description or module.__doc__
    for action in sub._choices_actions:  # the one-line summaries of ``pilefit --help``
        action.help = plain_text(action.help)
    for subparser in sub.choices.values():
        subparser.description = plain_text(subparser.description)
        for action in subparser._actions:
            action.help = plain_text(action.help)
    return parser


_ROLE = re.compile(r":[a-z]+(?::[a-z]+)?:`~?([^`]+)`")  # :func:`x`, :py:mod:`~a.b`
_LITERAL = re.compile(r"``([^`]+)``|`([^`]+)`")


def plain_text(text):
    """Help text without reStructuredText markup: ``:func:`x``` and double backquotes -> ``x``.

    Subcommands often take their description from the module docstring, written for the
    API documentation; ``--help`` shows plain text.
    """
    if not text:
        return text
    text = _ROLE.sub(lambda m: m.group(1), text)
    return _LITERAL.sub(lambda m: m.group(1) or m.group(2), text)


def one_line(text):
    """``text`` with its control characters escaped as in ``repr`` (a newline -> ``\\n``), so an
    error naming a file with a newline in its name stays one line."""
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in str(text))


def _parse(parser, argv):
    """Parse ``argv``; an unknown option is reported by the subcommand's parser, with its usage."""
    args, extra = parser.parse_known_args(argv)
    if extra:
        command = getattr(args, "command", None)
        sub = parser._subparsers._group_actions[0].choices.get(command) if command else None
        (sub or parser).error(f"unrecognized arguments: {' '.join(extra)}")
    return args


#: Exit status after Ctrl-C (128 + SIGINT) and after the reader of stdout went away
#: (128 + SIGPIPE), as a shell reports a process killed by these signals.
EXIT_INTERRUPTED = 130
EXIT_BROKEN_PIPE = 141


def interrupted(exc):
    """Whether ``exc`` was caused by Ctrl-C: a KeyboardInterrupt in its ``__cause__`` / ``__context__`` chain.

    A compiled (numba) kernel interrupted by SIGINT returns with the KeyboardInterrupt set, which
    the interpreter reports as ``SystemError: ... returned a result with an exception set``.
    """
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return True
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return False


def _silence_stdout():
    """Point stdout at /dev/null so the interpreter's final flush cannot fail again."""
    try:
        fd = os.open(os.devnull, os.O_WRONLY)
        os.dup2(fd, sys.stdout.fileno())
        os.close(fd)
    except (OSError, ValueError, AttributeError, io.UnsupportedOperation):
        pass  # stdout is not a file descriptor (e.g. captured by a test): nothing to flush


def main(argv=None):
    """Run the command line; returns the exit status.

    0 success; 2 a bad argument or input, or a failed write (one line on stderr:
    ``pilefit CMD: error: ...``); 130 interrupted (Ctrl-C; outputs are written under a
    temporary name and renamed, so nothing half-written is left); 141 the reader of the
    output closed the pipe (``pilefit info F | head``), reported silently.
    """
    name = "pilefit"
    try:
        parser = build_parser()
        args = _parse(parser, argv)
        if not getattr(args, "func", None):
            parser.print_help()
            return 0
        name = f"pilefit {args.command}"
        try:
            status = int(args.func(args) or 0)
            sys.stdout.flush()  # a closed pipe shows here, not in the interpreter's exit
            return status
        except BrokenPipeError:
            raise
        except (ValueError, OSError) as exc:  # library errors name the file and the problem
            print(f"{name}: error: {one_line(exc)}", file=sys.stderr)
            return 2
        except MemoryError:
            print(f"{name}: error: out of memory; reduce the size options", file=sys.stderr)
            return 2
        except SystemError as exc:  # guard: Ctrl-C inside a compiled kernel (any command)
            if not interrupted(exc):
                raise
            raise KeyboardInterrupt from None
    except KeyboardInterrupt:
        print(f"{name}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        _silence_stdout()
        return EXIT_BROKEN_PIPE


def _interrupt_handlers():
    """A SIGINT handler that notes the interrupt before raising KeyboardInterrupt, and an
    unraisable-exception hook that stays silent once it has: an interrupt inside numba's compiler
    leaves half-built llvmlite objects whose ``__del__`` fails as they are collected, which would
    print tracebacks after the one-line ``interrupted``."""
    # deferred: the parser (pilefit --help, the completion) never needs signal's enums
    import signal

    seen = []
    default_hook = sys.unraisablehook

    def on_sigint(signum, frame):
        seen.append(signum)
        raise KeyboardInterrupt

    def hook(unraisable):
        if not seen:
            default_hook(unraisable)

    signal.signal(signal.SIGINT, on_sigint)
    sys.unraisablehook = hook


def run():
    """The ``pilefit`` program: :func:`main`, then exit with its status.

    The process ends with ``os._exit`` once :func:`main` has returned and the streams are
    flushed: every output is complete by then (written to a temporary name and renamed, or
    cleaned up on an error), and pilefit registers no exit handlers. This skips the interpreter's
    teardown of numba's and LLVM's objects, about 0.1 s of every command (0.95 -> 0.83 s for
    ``pilefit fit --preset fast`` of a 24 x 24 BTF, measured), and after Ctrl-C it is needed:
    numba's worker threads may still be inside the interrupted parallel kernel, and a normal
    interpreter shutdown under them can crash (SIGSEGV) instead of exiting 130.
    """
    _interrupt_handlers()
    status = main()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # guard: a closed pipe (pilefit info | head) or stream
            pass
    os._exit(int(status or 0))


if __name__ == "__main__":
    run()
