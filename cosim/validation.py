"""Checking a parsed TOML mapping against a JSON Schema, with one-line errors that name the key.

Scenario and campaign files are both validated here so that both name an offending key the
same way (``plant.obstacles[0].radius``) and both keep the message short: a schema error
repeats the offending value, and a value can be an array of millions of numbers, so the
value is cut to :data:`MAX_VALUE_CHARS` characters.

A process that checks many mappings against one schema (a campaign's expansion: a thousand scenarios)
compiles it, from its :data:`COMPILE_AFTER`-th check on, with ``fastjsonschema`` (~60 ms once), which
finds a valid scenario valid in ~0.02 ms where ``jsonschema`` took ~0.5 ms. The two read the keywords
the schemas use (types, properties, required and unknown keys, ranges, enums, patterns, item counts)
alike. A mapping the compiled check refuses is checked by ``jsonschema`` as before, whose verdict stands
and whose first error is the message, so errors read as they did.
"""

from __future__ import annotations

import math

import fastjsonschema
import jsonschema

from symbolic.parameters import ParameterError

__all__ = ["COMPILE_AFTER", "MAX_VALUE_CHARS", "ScenarioError", "check_schema", "key_path", "non_finite", "short"]

#: Checks of one schema in a process after which it is compiled (a single scenario is not worth the compile).
COMPILE_AFTER = 50

#: Characters of an offending value (or any text taken from input) kept in an error message.
MAX_VALUE_CHARS = 120


class ScenarioError(ParameterError):
    """A scenario or campaign file (or mapping) is invalid; ``str()`` names the file and the key."""


def short(text, limit: int = MAX_VALUE_CHARS) -> str:
    """``text`` (or its ``repr``) cut to ``limit`` characters, with how much was left out."""
    text = text if isinstance(text, str) else repr(text)
    return text if len(text) <= limit else f"{text[:limit]}... ({len(text) - limit} more characters)"


def key_path(parts) -> str:
    """Dotted key of a path of keys and indices: ``("plant", "q_start", 0)`` -> ``plant.q_start[0]``."""
    out = ""
    for p in parts:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else str(p))
    return out


def non_finite(value, path: tuple = ()) -> tuple[str, float] | None:
    """The first (key, value) holding nan or inf: TOML allows them and JSON Schema's bounds let them pass."""
    if isinstance(value, float) and not math.isfinite(value):
        return key_path(path), value
    items = value.items() if isinstance(value, dict) else enumerate(value) if isinstance(value, list) else ()
    for key, item in items:
        found = non_finite(item, (*path, key))
        if found:
            return found
    return None


def _message(err: jsonschema.ValidationError) -> str:
    """jsonschema's message with the offending value cut short (it leads the message)."""
    text = err.message
    shown = repr(err.instance)
    if len(shown) > MAX_VALUE_CHARS and text.startswith(shown):
        text = short(shown) + text[len(shown):]
    return short(text, 4 * MAX_VALUE_CHARS)


def _error(err: jsonschema.ValidationError, source: str | None, root: str) -> ScenarioError:
    path = key_path(err.absolute_path)

    def under(key: str) -> str:
        return f"{path}.{key}" if path else key

    if err.validator == "additionalProperties":
        known = sorted(err.schema.get("properties", {}))
        extra = sorted(set(err.instance) - set(known))
        return ScenarioError(under(short(extra[0])), f"is not a known key (known: {', '.join(known)})", source)
    if err.validator == "required":
        missing = next(k for k in err.validator_value if k not in err.instance)
        return ScenarioError(under(missing), "is missing", source)
    return ScenarioError(path or root, f"is invalid: {_message(err)}", source)


_validators: dict[int, jsonschema.Draft202012Validator] = {}  # one per schema: building one costs
_compiled: dict[int, list] = {}  # id -> [schema, checks so far, compiled check or None]


def _compiled_valid(data: dict, schema: dict) -> bool:
    """Whether ``schema``'s compiled check finds ``data`` valid (``False`` while it is not compiled yet)."""
    entry = _compiled.get(id(schema))
    if entry is None or entry[0] is not schema:
        entry = _compiled[id(schema)] = [schema, 0, None]
    entry[1] += 1
    if entry[2] is None and entry[1] >= COMPILE_AFTER:
        entry[2] = fastjsonschema.compile(schema)
    if entry[2] is None:
        return False
    try:
        entry[2](data)
    except fastjsonschema.JsonSchemaException:
        return False
    return True


def check_schema(data: dict, schema: dict, source: str | None, root: str) -> None:
    """Raise :class:`ScenarioError` for the first nan/inf or schema violation in ``data``.

    Parameters
    ----------
    schema : dict
        A Draft 2020-12 JSON Schema.
    source : str or None
        The file ``data`` came from, named in the error.
    root : str
        What a key-less error is about (``scenario``, ``campaign``).
    """
    bad = non_finite(data)
    if bad:
        raise ScenarioError(bad[0] or root, f"must be finite, got {bad[1]}", source)
    validator = _validators.get(id(schema))
    if validator is None or validator.schema is not schema:
        validator = _validators[id(schema)] = jsonschema.Draft202012Validator(schema)
    if _compiled_valid(data, schema) or validator.is_valid(data):
        return
    errors = sorted(validator.iter_errors(data),
                    key=lambda e: (list(map(str, e.absolute_path)), e.message[:MAX_VALUE_CHARS]))
    if errors:
        raise _error(errors[0], source, root)
