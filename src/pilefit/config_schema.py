"""The config's JSON schema: reading it, and checking a config or a section of it against it.

* :func:`check_schema` -- a whole config (``workflow/schemas/config.schema.yaml``), every problem
  at once under its key, NaN and infinities refused, the schema's defaults filled in
  (:func:`pilefit.workflow_config.load_config` runs it first);
* :func:`check_section` -- one part of the schema, the command line's check (``pilefit register
  --set``, ``pilefit synth``);
* :func:`load_schema`, :func:`schema_part`, :func:`non_finite`; :class:`ConfigError`, the error
  of every config check.

This module never imports snakemake.
"""

from __future__ import annotations

import copy
import math
import os
from pathlib import Path

__all__ = ["ConfigError", "SCHEMA_PATH", "load_schema", "schema_part", "non_finite", "check_section", "check_schema"]

#: The config's JSON schema: the one place of the knobs' types and bounds.
SCHEMA_PATH = Path(__file__).resolve().parents[2] / "workflow" / "schemas" / "config.schema.yaml"


class ConfigError(ValueError):
    """A problem with the pipeline's configuration; the message names the key or the file."""


def _default_filling_validator(schema):
    """A Draft 2020-12 validator of ``schema`` that also sets the defaults of missing properties.

    The extension recipe of the jsonschema FAQ: before the ``properties`` keyword checks an
    object, every property with a ``default`` that the object lacks is set (a copy of the
    default), so nested objects that are themselves defaulted get their own defaults too.
    """
    # deferred: jsonschema (~0.1 s) only for a schema check (tile jobs import workflow_config for job_options)
    from jsonschema import Draft202012Validator, validators

    check_properties = Draft202012Validator.VALIDATORS["properties"]

    def properties(validator, props, instance, sub_schema):
        if validator.is_type(instance, "object"):
            for key, sub in props.items():
                if isinstance(sub, dict) and "default" in sub:
                    instance.setdefault(key, copy.deepcopy(sub["default"]))
        yield from check_properties(validator, props, instance, sub_schema)

    return validators.extend(Draft202012Validator, {"properties": properties})(schema)


#: Parsed schemas by (path, modification time, size): a process parses each file once.
_PARSED = {}


def _read_schema(path):
    # deferred with jsonschema: PyYAML only when the schema is read
    import yaml

    try:
        st = os.stat(path)
        key = (path, st.st_mtime_ns, st.st_size)
        if key not in _PARSED:
            with open(path) as f:  # LibYAML's parser where PyYAML has it: ~10x faster than Python's
                _PARSED[key] = yaml.load(f, Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader))
    except OSError as exc:
        raise ConfigError(f"cannot read the config schema {path}: {exc.strerror or exc}") from None
    return copy.deepcopy(_PARSED[key])  # the caller's own copy: nothing it changes reaches the cache


def load_schema(path=SCHEMA_PATH):
    """The parsed config schema (:data:`SCHEMA_PATH`); ConfigError where it cannot be read."""
    return _read_schema(str(path))


def schema_part(*keys, schema=None):
    """The sub-schema at ``keys`` of the config schema, e.g. ``('properties', 'register')``."""
    part = load_schema() if schema is None else schema
    for k in keys:
        part = part[k]
    return part


def non_finite(value, key=""):
    """Dotted keys of the NaN and infinite numbers in ``value`` (nested dicts and lists), in order."""
    if isinstance(value, float):
        return [] if math.isfinite(value) else [key or "(top level)"]
    if isinstance(value, dict):
        items = value.items()
    elif isinstance(value, (list, tuple)):
        items = enumerate(value)
    else:
        return []
    return [bad for k, v in items for bad in non_finite(v, f"{key}.{k}" if key else str(k))]


def _problems(instance, schema, prefix=""):
    """``'key: message'`` lines: the schema's problems of ``instance`` (defaults filled in) and its
    non-finite numbers, sorted by key."""
    validator = _default_filling_validator(schema)
    found = []
    for err in validator.iter_errors(instance):
        if err.context and err.validator in ("oneOf", "anyOf"):  # the deepest problem of a branch names the key
            sub = max(err.context, key=lambda e: len(e.absolute_path))
            err = sub if len(sub.absolute_path) > len(err.absolute_path) else err
        path = [prefix] if prefix else []
        path += [str(p) for p in err.absolute_path]
        found.append((".".join(path) or "(top level)", err.message))
    bad = non_finite(instance, prefix)  # their bound messages ('inf is greater than ...') say less
    found = [f for f in found if f[0] not in bad]
    found += [(k, f"{_number(instance, k, prefix)} is not a finite number") for k in bad]
    return [f"{k}: {m}" for k, m in sorted(found, key=lambda p: p[0])]


def _number(instance, key, prefix):
    """The value at the dotted ``key`` (below ``prefix``) of ``instance``."""
    parts = key.split(".")[(1 if prefix else 0):] if key != "(top level)" else []
    for p in parts:
        instance = instance[int(p)] if isinstance(instance, list) else instance[p]
    return instance


def check_section(values, keys, prefix):
    """Check ``values`` against the config schema's part at ``keys``: the command line's check.

    Parameters
    ----------
    values : dict   e.g. the registration knobs of ``pilefit register --set``
    keys : tuple of str   the part of the schema, e.g. ``('properties', 'register')``
    prefix : str   how the messages name the section (``'register'``)

    Returns
    -------
    dict   a copy of ``values`` with the schema's defaults filled in.

    Raises
    ------
    ConfigError
        Every problem in one line, ``register.window: 50000000.0 is greater than the maximum
        of 64; ...`` (types, bounds, NaN and infinities).
    """
    out = copy.deepcopy(values)
    problems = _problems(out, schema_part(*keys), prefix)
    if problems:
        raise ConfigError("; ".join(problems))
    return out


def check_schema(conf, schema, name="workflow/schemas/config.schema.yaml"):
    """Validate ``conf`` against the JSON ``schema`` and fill in its defaults, in place.

    Parameters
    ----------
    conf : dict   the configuration (Snakemake's ``config``); missing keys that have a default
        in the schema are set, recursively
    schema : dict   the parsed schema
    name : str   how messages name the schema

    Raises
    ------
    ConfigError
        Listing every problem, one per line, each under the dotted key it concerns
        (``fit.max_iterations: 'many' is not of type 'integer'``), NaN and infinite numbers
        among them (``datasets.x.btf.top_left.direction.0: nan is not a finite number``).
    """
    problems = [f"  {line}" for line in _problems(conf, schema)]
    if problems:
        raise ConfigError(f"invalid config (schema {name}):\n" + "\n".join(problems))
