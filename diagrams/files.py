"""Diagrams as files: :func:`diagram_to_dict`, :func:`diagram_from_dict`, :func:`save_diagram`, :func:`load_diagram`.

A diagram is written as what builds it: each block's class and the arguments
of the constructor call that made it (every block records them, see
:mod:`palpate.blocks.arguments`), the connections and the exported ports. The
file is TOML or JSON by its extension (``.toml``, ``.json``); the schema, top level::

    format = "palpate-diagram"
    version = 1
    name = "loop"
    dt = 0.001
    connections = [["ref.y", "err.u1"], ...]      # [source, destination], in the order made

    [blocks.pid]                                  # one table per block, in the order added
    class = "palpate.blocks.control:PID"
    args = { kp = 200.0, upper = { float = "inf" } }

    [blocks.sensor.diagram]                       # a nested diagram: the same keys but format and version
    ...

    [inputs.u]                                    # an exported input: its targets and width
    targets = ["plant.u"]
    width = { none = true }

    [outputs]                                     # an exported output: its source
    y = "plant.y"

Values: numbers, strings, booleans and lists as themselves (floats in their
shortest exact form); a numpy array as ``{array = [...nested lists...], dtype =
"float64", shape = [2, 2]}``; what neither format holds as a tagged table:
``{float = "inf"}``, ``{float = "-inf"}``, ``{float = "nan"}``, ``{none = true}``;
a function or class as ``{callable = "module:qualname"}`` (it must be importable
from that name: lambdas, closures, local classes and ``__main__`` are refused);
a height map, stiffness map, cleft or dataclass as ``{object = "module:qualname",
args = {...}}``; a state machine's :class:`~palpate.blocks.supervisory.Machine` as
``{machine = {...}}`` with its expressions in text (:mod:`.machine_text`). A plain
table with one key that is a tag name is written ``{dict = {...}}``.

Before writing, every block is rebuilt from what would be written and compared
with the original (ports, parameters, states, rate): a block changed after its
constructor ran is refused, since the file could not give it back.

Loading imports the modules a file names and calls the constructors of its
blocks (Block classes only) and objects (classes that record their arguments,
or dataclasses): like a pickle, load only files you trust.
"""

from __future__ import annotations

import dataclasses
import importlib
import inspect
import json
import math
import re
import tomllib
from pathlib import Path

import numpy as np

from .errors import DiagramError
from .io import write_text_atomically

FORMAT = "palpate-diagram"
VERSION = 1
"""The file format version this palpate writes; it reads this version and older."""

_TAGS = ("float", "none", "array", "callable", "object", "machine", "dict")
_TOP_KEYS = ("format", "version", "name", "dt", "blocks", "connections", "inputs", "outputs")
MAX_FILE_BYTES = 256 * 2**20
"""The largest diagram file :func:`load_diagram` reads (256 MiB)."""


class Unsaveable(DiagramError):
    """A block or value that a diagram file cannot hold, with the reason."""


# -- values ---------------------------------------------------------------------------


def _qualified_name(obj, where: str) -> str:
    """``module:qualname`` of a function or class, checked to import back to the same object."""
    target = getattr(obj, "py_func", obj)  # a numba dispatcher names its Python function
    module = getattr(target, "__module__", None)
    qualname = getattr(target, "__qualname__", None)
    if module is None or qualname is None:
        raise Unsaveable(f"{where}: {obj!r} has no module and qualified name to be saved by")
    if "<lambda>" in qualname:
        raise Unsaveable(f"{where}: {module}:{qualname} is a lambda, which a file cannot name; "
                         "define it with def at module level")
    if "<locals>" in qualname:
        raise Unsaveable(f"{where}: {module}:{qualname} is defined inside a function (a closure or local "
                         "class), which a file cannot name; define it at module level")
    if module == "__main__":
        raise Unsaveable(f"{where}: {qualname} is defined in __main__ (the running script), which another "
                         "process cannot import; move it into a module")
    try:
        found = resolve(f"{module}:{qualname}")
    except DiagramError:
        found = None
    if found is not obj and getattr(found, "py_func", found) is not target:
        raise Unsaveable(f"{where}: {module}:{qualname} does not import back to this object")
    return f"{module}:{qualname}"


def resolve(name: str):
    """The object named ``"module:qualname"``, or DiagramError naming what is missing."""
    if not isinstance(name, str) or name.count(":") != 1:
        raise DiagramError(f"a class or function is named 'module:qualname', got {name!r}")
    module_name, qualname = name.split(":")
    try:
        obj = importlib.import_module(module_name)
    except ImportError as exc:
        raise DiagramError(f"{name}: cannot import module {module_name!r} ({exc})") from None
    for part in qualname.split("."):
        if not hasattr(obj, part):
            raise DiagramError(f"{name}: module {module_name!r} has no {qualname!r}")
        obj = getattr(obj, part)
    return obj


def _float(v: float):
    if math.isfinite(v):
        return v
    return {"float": "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf")}


def _array_items(a: np.ndarray):
    if a.ndim == 0:
        return _scalar(a.item())
    return [_array_items(x) for x in a] if a.ndim > 1 else [_scalar(x) for x in a.tolist()]


def _scalar(v):
    return _float(v) if isinstance(v, float) else v


def encode(value, where: str):
    """``value`` as plain data for TOML and JSON (see the module docstring), or :class:`Unsaveable`."""
    from palpate.blocks.arguments import recorded_arguments

    if value is None:
        return {"none": True}
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return _float(float(value))
    if isinstance(value, str):
        return value
    if isinstance(value, np.ndarray):
        if value.dtype.kind not in "biuf":
            raise Unsaveable(f"{where}: an array of dtype {value.dtype} cannot be saved (numbers and booleans only)")
        return {"array": _array_items(value), "dtype": value.dtype.name, "shape": list(value.shape)}
    if isinstance(value, (list, tuple)):
        return [encode(v, f"{where}[{i}]") for i, v in enumerate(value)]
    if isinstance(value, dict):
        for key in value:
            if not isinstance(key, str):
                raise Unsaveable(f"{where}: a table's keys must be strings, got {key!r}")
        data = {k: encode(v, f"{where}[{k!r}]") for k, v in value.items()}
        return {"dict": data} if len(data) == 1 and next(iter(data)) in _TAGS else data
    if isinstance(value, type) or inspect.isroutine(value) or inspect.isroutine(getattr(value, "py_func", None)):
        return {"callable": _qualified_name(value, where)}
    from palpate.blocks.supervisory import Machine

    if isinstance(value, Machine):
        from .machine_text import machine_to_dict

        return {"machine": encode(machine_to_dict(value), where)}
    args = recorded_arguments(value)
    if args is None and hasattr(getattr(value, "__dict__", None), "get") and "_constructor_call" in value.__dict__:
        from palpate.blocks.arguments import unrecorded_reason

        raise Unsaveable(f"{where}: a {type(value).__qualname__}: {unrecorded_reason(value)}")
    if args is None and dataclasses.is_dataclass(value) and not isinstance(value, type):
        args = {f.name: getattr(value, f.name) for f in dataclasses.fields(value) if f.init}
    if args is None:
        raise Unsaveable(f"{where}: a {type(value).__module__}.{type(value).__qualname__} cannot be saved (it "
                         "records no constructor arguments and is not a number, array, string, list, table, "
                         "function or dataclass)")
    cls = _qualified_name(type(value), f"{where} (its class)")
    return {"object": cls, "args": {k: encode(v, f"{where}.{k}") for k, v in args.items()}}


def decode(data, where: str):
    """The value :func:`encode` wrote; DiagramError naming ``where`` for a malformed one."""
    if isinstance(data, list):
        return [decode(v, f"{where}[{i}]") for i, v in enumerate(data)]
    if not isinstance(data, dict):
        return data
    if len(data) == 1 or (set(data) in ({"array", "dtype", "shape"}, {"object", "args"})):
        tag = next(iter(data)) if len(data) == 1 else ("array" if "array" in data else "object")
        if tag == "none":
            return None
        if tag == "float":
            text = data["float"]
            if text not in ("inf", "-inf", "nan"):
                raise DiagramError(f"{where}: a tagged float is inf, -inf or nan, got {text!r}")
            return float(text)
        if tag == "array":
            return _decode_array(data, where)
        if tag == "callable":
            return resolve(data["callable"])
        if tag == "object":
            from palpate.blocks.arguments import construct

            args = data.get("args", {})
            if not isinstance(args, dict):
                raise DiagramError(f"{where}: an object's args are a table, got {args!r}")
            cls = resolve(data["object"])
            from palpate.blocks.arguments import RecordsArguments

            if not (isinstance(cls, type) and (issubclass(cls, RecordsArguments) or dataclasses.is_dataclass(cls))):
                raise DiagramError(f"{where}: {data['object']} is not a class that records its arguments or a "
                                   "dataclass, so a file does not make one")
            try:
                return construct(cls, {k: decode(v, f"{where}.{k}") for k, v in args.items()})
            except (TypeError, ValueError) as exc:
                raise DiagramError(f"{where}: {data['object']}(...) refused its saved arguments: {exc}") from exc
        if tag == "machine":
            from .machine_text import machine_from_dict

            return machine_from_dict(decode(data["machine"], where), where)
        if tag == "dict":
            return {k: decode(v, f"{where}[{k!r}]") for k, v in data["dict"].items()}
    return {k: decode(v, f"{where}[{k!r}]") for k, v in data.items()}


def _decode_array(data, where):
    try:
        dtype = np.dtype(data["dtype"])
    except TypeError:
        raise DiagramError(f"{where}: unknown array dtype {data['dtype']!r}") from None
    if dtype.kind not in "biuf":
        raise DiagramError(f"{where}: an array's dtype is a number or bool type, got {data['dtype']!r}")
    items = decode(data["array"], where)
    arr = np.array(items, dtype=dtype)
    shape = tuple(data["shape"])
    if arr.size == 0:
        arr = arr.reshape(shape)
    if arr.shape != shape:
        raise DiagramError(f"{where}: the array's values have shape {arr.shape}, its shape says {shape}")
    return arr


# -- diagrams -------------------------------------------------------------------------


def _block_entry(name: str, block, prefix: str) -> dict:
    from palpate.blocks.arguments import recorded_arguments, unrecorded_reason
    from palpate.blocks.base import Block

    where = f"block {prefix}{name!r}"
    if not isinstance(block, Block):  # a nested diagram
        return {"diagram": _diagram_body(block, f"{prefix}{name}.")}
    args = recorded_arguments(block)
    cls = type(block)
    if args is None:
        raise Unsaveable(f"{where} ({cls.__name__}): {unrecorded_reason(block)}, so a file cannot rebuild it")
    entry = {"class": _qualified_name(cls, f"{where}: its class")}
    entry["args"] = {k: encode(v, f"{where}, argument {k!r}") for k, v in args.items()}
    _check_rebuilds(where, block, entry)
    return entry


def _check_rebuilds(where: str, block, entry: dict) -> None:
    """The block made again from ``entry`` declares what ``block`` declares, or :class:`Unsaveable`."""
    rebuilt = _make_block(entry, where)

    def ports(b):
        return ({n: p.declared_width for n, p in b.inputs.items()}, {n: p.declared_width for n, p in b.outputs.items()})

    differences = []
    if ports(rebuilt) != ports(block):
        differences.append("its ports")
    for kind in ("params", "states"):
        mine, theirs = getattr(block, kind), getattr(rebuilt, kind)
        if list(mine) != list(theirs):
            differences.append(f"its {kind} {list(mine)} (rebuilt: {list(theirs)})")
            continue
        for key in mine:
            a, b = np.asarray(mine[key]), np.asarray(theirs[key])
            if a.shape != b.shape or a.tobytes() != b.tobytes():
                differences.append(f"{kind[:-1]} {key!r}")
    for attr in ("rate", "offset", "sample_time"):
        if getattr(block, attr) != getattr(rebuilt, attr):
            differences.append(attr)
    if differences:
        raise Unsaveable(f"{where} ({type(block).__name__}): {', '.join(differences)} differ from what its "
                         "constructor arguments give; it was changed after construction, and a file holds "
                         "only the constructor call")


def _make_block(entry: dict, where: str):
    from palpate.blocks.arguments import construct
    from palpate.blocks.base import Block

    cls = resolve(entry["class"])
    if not (isinstance(cls, type) and issubclass(cls, Block)):
        raise DiagramError(f"{where}: {entry['class']} is not a Block class")
    args = entry.get("args", {})
    if not isinstance(args, dict):
        raise DiagramError(f"{where}: args must be a table of argument names, got {args!r}")
    values = {k: decode(v, f"{where}, argument {k!r}") for k, v in args.items()}
    try:
        return construct(cls, values)
    except (TypeError, ValueError) as exc:
        raise DiagramError(f"{where}: {entry['class']}(...) refused its saved arguments: {exc}") from exc


def _diagram_body(diagram, prefix: str = "") -> dict:
    body = {"name": diagram.name, "dt": encode(diagram.dt, "dt"),
            "blocks": {name: _block_entry(name, block, prefix) for name, block in diagram.blocks.items()},
            "connections": [[str(src), str(dst)] for dst, src in diagram.connections.items()],
            "inputs": {name: {"targets": [str(t) for t in targets], "width": encode(width, f"input {name!r} width")}
                       for name, (targets, width) in diagram.exported_inputs.items()},
            "outputs": {name: str(src) for name, src in diagram.exported_outputs.items()}}
    return body


def diagram_to_dict(diagram) -> dict:
    """The diagram as the file's data (the schema of the module docstring), or :class:`Unsaveable`."""
    return {"format": FORMAT, "version": VERSION, **_diagram_body(diagram)}


def _expect(data, kind, where):
    if not isinstance(data, kind):
        what = {dict: "a table", list: "a list", str: "a string"}[kind]
        raise DiagramError(f"{where} must be {what}, got {data!r}")
    return data


def _build(data: dict, where: str, cls):
    unknown = sorted(set(data) - set(_TOP_KEYS))
    if unknown:
        raise DiagramError(f"{where}: unknown keys {unknown}; a diagram has {', '.join(_TOP_KEYS)}")
    d = cls(dt=decode(data.get("dt", {"none": True}), f"{where}: dt"), name=data.get("name", "diagram"))
    for name, entry in _expect(data.get("blocks", {}), dict, f"{where}: blocks").items():
        _expect(entry, dict, f"{where}: block {name!r}")
        if "diagram" in entry:
            d.add(name, _build(_expect(entry["diagram"], dict, f"{where}: block {name!r} diagram"),
                               f"{where}: block {name!r}", cls))
        elif "class" in entry:
            d.add(name, _make_block(entry, f"{where}: block {name!r}"))
        else:
            raise DiagramError(f"{where}: block {name!r} needs a class (and args) or a diagram, got keys {list(entry)}")
    for pair in _expect(data.get("connections", []), list, f"{where}: connections"):
        if not (isinstance(pair, list) and len(pair) == 2 and all(isinstance(p, str) for p in pair)):
            raise DiagramError(f"{where}: a connection is [source, destination], got {pair!r}")
        d.connect(pair[0], pair[1])
    for name, spec in _expect(data.get("inputs", {}), dict, f"{where}: inputs").items():
        _expect(spec, dict, f"{where}: input {name!r}")
        d.export_input(name, *_expect(spec.get("targets", []), list, f"{where}: input {name!r} targets"),
                       width=decode(spec.get("width", {"none": True}), f"{where}: input {name!r} width"))
    for name, source in _expect(data.get("outputs", {}), dict, f"{where}: outputs").items():
        d.export_output(name, _expect(source, str, f"{where}: output {name!r}"))
    return d


def diagram_from_dict(data: dict, where: str = "diagram", *, cls):
    """The diagram (of class ``cls``, :class:`~palpate.diagrams.Diagram`) that :func:`diagram_to_dict`
    described; ``Diagram.from_dict(data)`` calls this."""
    _expect(data, dict, where)
    if data.get("format") != FORMAT:
        raise DiagramError(f"{where}: not a palpate diagram (format must be {FORMAT!r}, got {data.get('format')!r})")
    version = data.get("version")
    if isinstance(version, bool) or not isinstance(version, int) or version < 1:
        raise DiagramError(f"{where}: version must be a positive integer, got {version!r}")
    if version > VERSION:
        raise DiagramError(f"{where}: written in diagram format version {version} by a newer palpate; this palpate "
                           f"reads version {VERSION} and older: upgrade palpate to load it")
    return _build(data, where, cls)


def _format_of(path: Path) -> str:
    suffix = path.suffix.lower()
    if suffix not in (".toml", ".json"):
        raise DiagramError(f"{path}: a diagram file ends in .toml or .json, got {suffix or 'no extension'!r}")
    return suffix[1:]


_INLINE = 100
"""Arrays whose one-line form is at most this many characters are written on one line."""
_INNERMOST_ARRAY = re.compile(r"\[\n((?:[ ]*[^\]\s][^\n]*,\n)+)[ ]*\]")


def _json_text(value, indent: str = "") -> str:
    inner = indent + " "
    if isinstance(value, dict) and value:
        items = [f"{inner}{json.dumps(k)}: {_json_text(v, inner)}" for k, v in value.items()]
        return "{\n" + ",\n".join(items) + f"\n{indent}}}"
    if isinstance(value, list) and value:
        flat = json.dumps(value, allow_nan=False)
        if len(flat) <= _INLINE:
            return flat
        return "[\n" + ",\n".join(inner + _json_text(v, inner) for v in value) + f"\n{indent}]"
    return json.dumps(value, allow_nan=False)


def _compact_toml(text: str) -> str:
    """tomli-w's text with each array that fits in :data:`_INLINE` characters on one line."""
    def join(match):
        items = [line.strip()[:-1] for line in match.group(1).splitlines()]
        one = "[" + ", ".join(items) + "]"
        return one if len(one) <= _INLINE else match.group(0).replace("[\n", "[\x00\n", 1)

    while True:
        new = _INNERMOST_ARRAY.sub(join, text)
        if new == text:
            return new.replace("[\x00\n", "[\n")
        text = new


def dumps(data: dict, fmt: str) -> str:
    """``data`` as the text of a ``.json`` or ``.toml`` file: exact, short arrays on one line.

    The compact form is checked to read back as ``data``; tomli-w's own text is used if not.
    """
    if fmt == "json":
        text = _json_text(data) + "\n"
        return text if json.loads(text) == data else json.dumps(data, indent=1, allow_nan=False) + "\n"
    import tomli_w

    plain = tomli_w.dumps(data)
    compact = _compact_toml(plain)
    return compact if tomllib.loads(compact) == data else plain


def save_diagram(diagram, path) -> Path:
    """Write the diagram to ``path`` (``.toml`` or ``.json``), whole or not at all."""
    path = Path(path)
    fmt = _format_of(path)
    write_text_atomically(path, dumps(diagram_to_dict(diagram), fmt))
    return path


def read_data(path, *, what: str = "diagram", fmt: str | None = None) -> dict:
    """The table in a ``.toml`` or ``.json`` file (``fmt``: by the extension), or DiagramError naming
    the file and the fault."""
    path = Path(path)
    fmt = fmt or _format_of(path)
    try:
        with open(path, "rb") as fh:
            raw = fh.read(MAX_FILE_BYTES + 1)
    except FileNotFoundError:
        raise DiagramError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise DiagramError(f"{path}: is a folder, not a {what} file") from None
    except OSError as exc:
        raise DiagramError(f"{path}: cannot read it ({exc.strerror or exc})") from None
    if len(raw) > MAX_FILE_BYTES:
        raise DiagramError(f"{path}: larger than {MAX_FILE_BYTES // 2**20} MiB; not a {what} file")
    try:
        text = raw.decode("utf-8-sig")
        data = json.loads(text) if fmt == "json" else tomllib.loads(text)
    except UnicodeDecodeError:
        raise DiagramError(f"{path}: not UTF-8 text") from None
    except (ValueError, tomllib.TOMLDecodeError) as exc:
        raise DiagramError(f"{path}: not valid {fmt.upper()}: {exc}") from None
    if not isinstance(data, dict):
        raise DiagramError(f"{path}: a {what} file holds a table at the top, got {type(data).__name__}")
    return data


def load_diagram(path, *, cls):
    """The diagram (of class ``cls``) saved in ``path`` by :func:`save_diagram`; ``Diagram.load(path)`` calls this."""
    return diagram_from_dict(read_data(path), str(path), cls=cls)


# -- parameters on their own ----------------------------------------------------------


def save_params(sim, path) -> Path:
    """Write every parameter of ``sim`` (``sim.params``) to ``path`` as JSON, ``{name: [values...]}``.

    Values are flattened row-major; infinities as ``{"float": "inf"}`` (JSON has none).
    """
    path = Path(path)
    data = {name: [_float(v) for v in np.ravel(sim.get_param(name)).tolist()] for name in sim.params}
    write_text_atomically(path, json.dumps(data, indent=1, allow_nan=False) + "\n")
    return path


def load_params(sim, path) -> list[str]:
    """Set the parameters saved in ``path`` (by :func:`save_params`) on ``sim``; returns their names.

    Every name must be one of ``sim.params`` and give as many values as that parameter
    holds; otherwise nothing is set and DiagramError names the unknown names and the wrong
    widths. A value ``sim.set_param`` refuses leaves every parameter as it was.
    """
    path = Path(path)
    data = read_data(path, what="parameter", fmt="json")
    known = sim.params
    unknown = [name for name in data if name not in known]
    wrong, values = [], {}
    for name, given in data.items():
        if name in unknown:
            continue
        current = sim.get_param(name)
        flat = decode(given, f"{path}: {name}") if isinstance(given, list) else None
        if flat is None or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in flat):
            raise DiagramError(f"{path}: {name} must be a list of numbers, got {given!r}")
        if len(flat) != current.size:
            wrong.append(f"{name} holds {current.size} value{'s' if current.size != 1 else ''}, the file gives "
                         f"{len(flat)}")
            continue
        values[name] = np.array(flat, dtype=np.float64).reshape(current.shape)
    problems = []
    if unknown:
        problems.append(f"unknown parameters {unknown} (this diagram's: {known[:20]}{' ...' if len(known) > 20 else ''})")
    if wrong:
        problems.append("wrong widths: " + "; ".join(wrong))
    if problems:
        raise DiagramError(f"{path}: " + "; ".join(problems))
    before = {name: sim.get_param(name) for name in values}
    try:
        for name, value in values.items():
            sim.set_param(name, value)
    except (DiagramError, ValueError) as exc:
        for name, value in before.items():
            sim.set_param(name, value)
        raise DiagramError(f"{path}: {exc}") from None
    return list(values)
