"""Generic conversion between record dataclasses and JSON values, and their JSON Schemas.

Everything is derived from the dataclass fields and their type hints, so a field added to
``hsslam.robot.records`` is logged without touching this module (a field with a default also
reads logs written before it existed). Supported hints: ``int``, ``float``, ``bool``, ``str``,
``None``, ``X | None`` and other unions, ``np.ndarray``, nested dataclasses, ``list[X]``,
``tuple[X, ...]``, ``tuple[X, Y]``, ``dict[str, X]``, ``Literal[...]`` and ``Any``.

JSON conventions (JSON has no inf/NaN, and Foxglove's parser rejects ``Infinity``):

- a float is a JSON number, or one of the strings ``"inf"``, ``"-inf"``, ``"nan"``;
- an array is ``{"dtype": "float64", "shape": [n, 2], "data": [flat, row-major]}``; the
  dtype is a numpy name of kind bool, int, uint or float; float elements follow the float
  rule. Float64 values round-trip exactly (Python writes the shortest exact repr), and so
  do float32 ones (widened on write, narrowed on read).
"""

from __future__ import annotations

import dataclasses
import functools
import math
import types
import typing
from typing import Any

import numpy as np

from hsslam.errors import LogError

NONFINITE = {"inf": math.inf, "-inf": -math.inf, "nan": math.nan}
_ARRAY_KINDS = "biuf"

FLOAT_SCHEMA: dict[str, Any] = {
    "anyOf": [{"type": "number"}, {"type": "string", "enum": list(NONFINITE)}]
}


def _array_schema() -> dict[str, Any]:
    return {
        "type": "object",
        "description": "numpy array: dtype name, shape, row-major flat data",
        "properties": {
            "dtype": {"type": "string"},
            "shape": {"type": "array", "items": {"type": "integer", "minimum": 0}},
            "data": {
                "type": "array",
                "items": {"anyOf": [*FLOAT_SCHEMA["anyOf"], {"type": "boolean"}]},
            },
        },
        "required": ["dtype", "shape", "data"],
    }


@functools.cache
def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _fields(cls: type) -> list[tuple[dataclasses.Field[Any], Any]]:
    hints = _hints(cls)
    return [(f, hints[f.name]) for f in dataclasses.fields(cls)]


def _is_union(hint: Any) -> bool:
    return typing.get_origin(hint) in (typing.Union, types.UnionType)


def _is_array(hint: Any) -> bool:
    return hint is np.ndarray or typing.get_origin(hint) is np.ndarray


def _has_default(f: dataclasses.Field[Any]) -> bool:
    return f.default is not dataclasses.MISSING or f.default_factory is not dataclasses.MISSING


# -- encoding ---------------------------------------------------------------------------


def encode_float(x: Any) -> float | str:
    """A float as a JSON value: the number itself, or ``"inf"``/``"-inf"``/``"nan"``."""
    v = float(x)
    if math.isfinite(v):
        return v
    if math.isnan(v):
        return "nan"
    return "inf" if v > 0 else "-inf"


def encode_array(a: Any, where: str) -> dict[str, Any]:
    """An array as ``{"dtype", "shape", "data"}`` (see the module docstring)."""
    arr = np.asarray(a)
    if arr.dtype.kind not in _ARRAY_KINDS:
        raise LogError(f"{where}: cannot log an array of dtype {arr.dtype}")
    flat = arr.ravel()
    data = flat.tolist()
    if arr.dtype.kind == "f":
        bad = ~np.isfinite(flat)
        if bad.any():
            for i in np.flatnonzero(bad).tolist():
                data[i] = encode_float(flat[i])
    return {"dtype": arr.dtype.name, "shape": list(arr.shape), "data": data}


def to_json(value: Any, hint: Any = Any, where: str = "value") -> Any:
    """Convert ``value`` (declared type ``hint``) to a JSON-native value.

    Raises
    ------
    LogError
        If the value does not fit its declared type or cannot be represented; the message
        names the field path ``where``.
    """
    if hint is Any or hint is object:
        return free_to_json(value, where)
    if _is_array(hint):
        return encode_array(value, where)
    if dataclasses.is_dataclass(hint):
        return encode_fields(value, hint, where)
    if hint is type(None):
        if value is not None:
            raise LogError(f"{where}: expected None, got {value!r}")
        return None
    if _is_union(hint):
        return _union_to_json(value, hint, where)
    scalar = _SCALAR_TO_JSON.get(hint)
    if scalar is not None:
        return scalar(value, where)
    return _generic_to_json(value, hint, where)


def _union_to_json(value: Any, hint: Any, where: str) -> Any:
    """``None`` if the union allows it, else the value as the first arm it fits."""
    args = typing.get_args(hint)
    if value is None and type(None) in args:
        return None
    for arm in args:
        if arm is type(None):
            continue
        try:
            return to_json(value, arm, where)
        except LogError:
            pass
    raise LogError(f"{where}: {value!r} fits none of {hint}")


def _bool_to_json(value: Any, where: str) -> bool:
    if not isinstance(value, bool | np.bool_):
        raise LogError(f"{where}: expected bool, got {value!r}")
    return bool(value)


def _int_to_json(value: Any, where: str) -> int:
    if isinstance(value, bool | np.bool_) or not isinstance(value, int | np.integer):
        raise LogError(f"{where}: expected int, got {value!r}")
    return int(value)


def _float_to_json(value: Any, where: str) -> float | str:
    if isinstance(value, bool | np.bool_) or not isinstance(
        value, int | float | np.integer | np.floating
    ):
        raise LogError(f"{where}: expected float, got {value!r}")
    return encode_float(value)


def _str_to_json(value: Any, where: str) -> str:
    if not isinstance(value, str):
        raise LogError(f"{where}: expected str, got {value!r}")
    return value


_SCALAR_TO_JSON: dict[Any, Any] = {
    bool: _bool_to_json,
    int: _int_to_json,
    float: _float_to_json,
    str: _str_to_json,
}


def _is_fixed_tuple(origin: Any, args: tuple[Any, ...]) -> bool:
    """``tuple[X, Y]`` (one hint per item), as opposed to ``tuple[X, ...]`` and lists."""
    return origin is tuple and not (len(args) == 2 and args[1] is Ellipsis)


def _generic_to_json(value: Any, hint: Any, where: str) -> Any:
    """``Literal[...]``, ``list``, ``tuple`` and ``dict`` hints."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin is typing.Literal:
        if value not in args:
            raise LogError(f"{where}: {value!r} is not one of {list(args)}")
        return value
    if origin in (list, tuple):
        return _sequence_to_json(value, origin, args, where)
    if origin is dict:
        if not isinstance(value, dict):
            raise LogError(f"{where}: expected a dict, got {type(value).__name__}")
        value_hint = args[1] if args else Any
        return {str(k): to_json(v, value_hint, f"{where}.{k}") for k, v in value.items()}
    raise LogError(f"{where}: unsupported field type {hint!r} for a run log")


def _sequence_to_json(value: Any, origin: Any, args: tuple[Any, ...], where: str) -> list:
    if isinstance(value, str | bytes) or not hasattr(value, "__iter__"):
        raise LogError(f"{where}: expected a sequence, got {type(value).__name__}")
    items = list(value)
    if _is_fixed_tuple(origin, args):
        if len(items) != len(args):
            raise LogError(f"{where}: expected {len(args)} items, got {len(items)}")
        return [
            to_json(v, h, f"{where}[{i}]") for i, (v, h) in enumerate(zip(items, args, strict=True))
        ]
    item_hint = args[0] if args else Any
    return [to_json(v, item_hint, f"{where}[{i}]") for i, v in enumerate(items)]


def free_to_json(value: Any, where: str = "value") -> Any:
    """Convert a free-form value (caller-given dicts: world reference, robot parameters,
    events) to JSON-native types: numpy scalars to numbers, arrays and tuples to lists,
    dataclasses to dicts, non-finite floats to ``"inf"``/``"-inf"``/``"nan"`` (these stay
    strings on reading: there is no type to restore them from)."""
    if value is None or isinstance(value, bool | str):
        return value
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, int | np.integer):
        return int(value)
    if isinstance(value, float | np.floating):
        return encode_float(value)
    if isinstance(value, np.ndarray):
        return [free_to_json(v, f"{where}[{i}]") for i, v in enumerate(value.tolist())]
    if isinstance(value, dict):
        return {str(k): free_to_json(v, f"{where}.{k}") for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [free_to_json(v, f"{where}[{i}]") for i, v in enumerate(value)]
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        if hasattr(value, "to_dict"):
            return free_to_json(value.to_dict(), where)
        return free_to_json(dataclasses.asdict(value), where)
    raise LogError(f"{where}: cannot log a value of type {type(value).__name__}")


# -- decoding ---------------------------------------------------------------------------


def _type_name(v: Any) -> str:
    return "null" if v is None else type(v).__name__


def decode_float(v: Any, where: str) -> float:
    """Inverse of :func:`encode_float`; anything else raises :class:`LogError`."""
    if type(v) is float or type(v) is int:
        return float(v)
    if type(v) is str and v in NONFINITE:
        return NONFINITE[v]
    raise LogError(f"{where}: expected a number, got {_type_name(v)} {v!r:.40}")


def decode_array(v: Any, where: str) -> np.ndarray:
    """Inverse of :func:`encode_array`, checking dtype, shape and every element's type."""
    if not isinstance(v, dict) or not {"dtype", "shape", "data"} <= v.keys():
        raise LogError(f"{where}: expected an array object {{dtype, shape, data}}")
    try:
        dtype = np.dtype(v["dtype"])
    except TypeError:
        raise LogError(f"{where}.dtype: unknown dtype {v['dtype']!r}") from None
    if dtype.kind not in _ARRAY_KINDS:
        raise LogError(f"{where}.dtype: unsupported dtype {v['dtype']!r}")
    shape, data = v["shape"], v["data"]
    if not isinstance(shape, list) or not all(type(n) is int and n >= 0 for n in shape):
        raise LogError(f"{where}.shape: expected a list of non-negative ints, got {shape!r}")
    if not isinstance(data, list) or len(data) != math.prod(shape):
        raise LogError(f"{where}.data: expected a list of {math.prod(shape)} values")
    if dtype.kind == "f":
        if not all(type(x) is float or type(x) is int for x in data):
            data = [decode_float(x, f"{where}.data[{i}]") for i, x in enumerate(data)]
    elif dtype.kind == "b":
        if not all(type(x) is bool for x in data):
            raise LogError(f"{where}.data: expected booleans")
    elif not all(type(x) is int for x in data):
        raise LogError(f"{where}.data: expected integers")
    try:
        return np.array(data, dtype=dtype).reshape(shape)
    except OverflowError:
        raise LogError(f"{where}.data: value out of range for {dtype.name}") from None


def from_json(v: Any, hint: Any = Any, where: str = "value") -> Any:
    """Inverse of :func:`to_json`: rebuild a value of type ``hint`` from JSON ``v``.

    Unknown keys of a dataclass object are ignored (a newer writer of the same schema
    version may add fields); a missing key takes the field's default, else raises.

    Raises
    ------
    LogError
        Naming the field path ``where`` and what was found there.
    """
    if hint is Any or hint is object:
        return v
    if _is_array(hint):
        return decode_array(v, where)
    if dataclasses.is_dataclass(hint):
        return hint(**decode_fields(v, hint, where))
    if hint is type(None):
        if v is not None:
            raise LogError(f"{where}: expected null, got {_type_name(v)}")
        return None
    if _is_union(hint):
        return _union_from_json(v, hint, where)
    scalar = _SCALAR_FROM_JSON.get(hint)
    if scalar is not None:
        return scalar(v, where)
    return _generic_from_json(v, hint, where)


def _union_from_json(v: Any, hint: Any, where: str) -> Any:
    """``None`` for null if the union allows it, else the value as the first arm it fits."""
    args = typing.get_args(hint)
    if v is None and type(None) in args:
        return None
    for arm in args:
        if arm is type(None):
            continue
        try:
            return from_json(v, arm, where)
        except LogError:
            pass
    raise LogError(f"{where}: {_type_name(v)} {v!r:.40} fits none of {hint}")


def _bool_from_json(v: Any, where: str) -> bool:
    if type(v) is not bool:
        raise LogError(f"{where}: expected a boolean, got {_type_name(v)}")
    return v


def _int_from_json(v: Any, where: str) -> int:
    if type(v) is not int:
        raise LogError(f"{where}: expected an integer, got {_type_name(v)} {v!r:.40}")
    return v


def _str_from_json(v: Any, where: str) -> str:
    if type(v) is not str:
        raise LogError(f"{where}: expected a string, got {_type_name(v)}")
    return v


_SCALAR_FROM_JSON: dict[Any, Any] = {
    bool: _bool_from_json,
    int: _int_from_json,
    float: decode_float,
    str: _str_from_json,
}


def _generic_from_json(v: Any, hint: Any, where: str) -> Any:
    """``Literal[...]``, ``list``, ``tuple`` and ``dict`` hints."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin is typing.Literal:
        if v not in args:
            raise LogError(f"{where}: {v!r:.40} is not one of {list(args)}")
        return v
    if origin in (list, tuple):
        return _sequence_from_json(v, origin, args, where)
    if origin is dict:
        if not isinstance(v, dict):
            raise LogError(f"{where}: expected an object, got {_type_name(v)}")
        value_hint = args[1] if args else Any
        return {k: from_json(x, value_hint, f"{where}.{k}") for k, x in v.items()}
    raise LogError(f"{where}: unsupported field type {hint!r} for a run log")


def _sequence_from_json(v: Any, origin: Any, args: tuple[Any, ...], where: str) -> list | tuple:
    if not isinstance(v, list):
        raise LogError(f"{where}: expected a list, got {_type_name(v)}")
    if _is_fixed_tuple(origin, args):
        if len(v) != len(args):
            raise LogError(f"{where}: expected {len(args)} items, got {len(v)}")
        return tuple(
            from_json(x, h, f"{where}[{i}]") for i, (x, h) in enumerate(zip(v, args, strict=True))
        )
    item_hint = args[0] if args else Any
    items = [from_json(x, item_hint, f"{where}[{i}]") for i, x in enumerate(v)]
    return tuple(items) if origin is tuple else items


def encode_fields(obj: Any, cls: type, where: str, exclude: frozenset[str] = frozenset()) -> dict:
    """The JSON object of dataclass ``obj`` (of type ``cls``) without the ``exclude`` fields."""
    if not isinstance(obj, cls):
        raise LogError(f"{where}: expected {cls.__name__}, got {type(obj).__name__}")
    return {
        f.name: to_json(getattr(obj, f.name), h, f"{where}.{f.name}")
        for f, h in _fields(cls)
        if f.name not in exclude
    }


def decode_fields(
    v: Any, cls: type, where: str, exclude: frozenset[str] = frozenset()
) -> dict[str, Any]:
    """Constructor keyword arguments of ``cls`` from its JSON object, without ``exclude``."""
    if not isinstance(v, dict):
        raise LogError(f"{where}: expected an object for {cls.__name__}, got {_type_name(v)}")
    kwargs = {}
    for f, h in _fields(cls):
        if f.name in exclude:
            continue
        if f.name in v:
            kwargs[f.name] = from_json(v[f.name], h, f"{where}.{f.name}")
        elif not _has_default(f):
            raise LogError(f"{where}.{f.name}: missing field")
    return kwargs


# -- JSON Schema ------------------------------------------------------------------------


def json_schema(
    hint: Any, where: str = "schema", exclude: frozenset[str] = frozenset()
) -> dict[str, Any]:
    """The JSON Schema (draft 2020-12 vocabulary, no ``$ref``: Foxglove reads it inline) of
    the JSON form of ``hint``. Dataclass objects allow extra properties (forward
    compatibility) and require the fields that have no default."""
    if hint is Any or hint is object:
        return {}
    if _is_array(hint):
        return _array_schema()
    if dataclasses.is_dataclass(hint):
        fields = [(f, h) for f, h in _fields(hint) if f.name not in exclude]
        return {
            "type": "object",
            "title": hint.__name__,
            "properties": {f.name: json_schema(h, f"{where}.{f.name}") for f, h in fields},
            "required": [f.name for f, _ in fields if not _has_default(f)],
        }
    if hint is type(None):
        return {"type": "null"}
    if _is_union(hint):
        return {"anyOf": [json_schema(a, where) for a in typing.get_args(hint)]}
    simple = {bool: "boolean", int: "integer", str: "string"}
    if hint in simple:
        return {"type": simple[hint]}
    if hint is float:
        return dict(FLOAT_SCHEMA)
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin is typing.Literal:
        return {"enum": list(args)}
    if origin in (list, tuple):
        if _is_fixed_tuple(origin, args):
            return {
                "type": "array",
                "prefixItems": [json_schema(a, where) for a in args],
                "minItems": len(args),
                "maxItems": len(args),
            }
        return {"type": "array", "items": json_schema(args[0] if args else Any, where)}
    if origin is dict:
        return {"type": "object", "additionalProperties": json_schema(args[1] if args else Any)}
    raise LogError(f"{where}: unsupported field type {hint!r} for a run log")
