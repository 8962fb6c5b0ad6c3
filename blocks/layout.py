"""Kernel offsets generated from declarations: named contiguous fields of a flat float64 array.

A block's kernels see its states, inputs, parameters and outputs as flat arrays
``x``, ``u``, ``p``, ``y`` (declaration order, row-major). A kernel that reads
``x[7]`` must agree with what the constructor declared; :class:`Fields` makes
that agreement mechanical. One description, a sequence of ``(name, size)``
pairs, gives both:

1. the offsets the kernels use, as plain module-level integers (numba reads
   them as compile-time constants)::

       STATE = Fields("Monitor state", ("seen", 1), ("ring", 9), ("table", None))
       X_SEEN, X_RING = STATE.offset("seen", "ring")      # 0, 1
       TABLE = STATE.offset("table")                      # 10

   The offset of field i is the sum of the sizes of fields 0..i-1 (Eq. 1:
   ``offset_i = sum_{j<i} size_j``), so it cannot be typed wrong;

2. the check, at construction, that the block declared exactly these fields in
   this order with these sizes: :meth:`Fields.check` (or the declaring helpers
   :meth:`Fields.declare_states` and :meth:`Fields.declare_outputs`, which
   declare in layout order and then check). A mismatch raises ``ValueError``
   naming the block and the field, so a kernel offset can never silently
   disagree with the declarations.

A size is a non-negative int, another :class:`Fields` (a nested record, whose
field ``"b"`` inside field ``"a"`` is ``"a.b"``), or ``None`` for a field whose
size is only known per instance (a table sized by a constructor argument).
Offsets of fields after a ``None`` field are not constants and are refused;
the kernel computes those from sizes it reads from ``p``.

Kernel parameter arrays that :meth:`Block.pack_params` builds (headers of
derived coefficients, not the declared parameters) are packed by
:meth:`Fields.pack`, which refuses a value of the wrong size by name.

**Offsets by name.** :attr:`Fields.at` is a namedtuple of the offsets (a nested
record is a namedtuple of its fields' absolute offsets plus its own ``start``);
numba reads a module-level namedtuple as compile-time constants, so a kernel
writes ``x[_X.clock]`` and compiles to the same code as ``x[0]``::

    _X = Fields("ScanPath state", ("clock", 1)).at
    x[_X.clock] += 1.0

**Sizes per channel or by a count.** A size may also be a count name (``"w"``,
the block's width, or any name: ``"n"``) or a product of names and ints
(``("n", "w")``: n rows of w values, row-major; ``(5, "sections")``). Such a
field's offset, and every later one, depends on the instance. The declaration
gives it in one of two ways, never as numbers written by hand:

- :meth:`linear` (bases linear in one count, as compile-time constants): field f
  starts at ``base.f + per_w.f * w``, with w the width the kernel reads from
  ``y.size``::

      HISTORY = Fields("MovingAverage history", ("position", 1), ("sum", "w"), ("ring", ("n", "w")))
      BASE, PER_W = HISTORY.linear("w")
      ring = BASE.ring + PER_W.ring * w                      # in the kernel

- :meth:`header` and :meth:`bases` (any sizes): the record of the bases, packed
  into the kernel parameters by ``pack_params`` and read by name from ``p``
  (:meth:`headed` builds a record that starts with its own header)::

      PARAMS = Fields.headed("Step kernel parameters", ("tick", 1), ("initial", "w"), ("final", "w"))
      PARAMS.pack(dims={"w": w}, at=PARAMS.bases(w=w), tick=..., initial=..., final=...)
      final = int(p[PARAMS.at.at.final])                      # in the kernel (PARAMS.at held as a constant)

:attr:`strides` gives the row stride of a field declared with a shape
(``("K", (3, 3))``: 3), and :meth:`resolve` the concrete layout for given counts.
The declaring helpers take the same counts as ``dims={"n": n, "w": w}``.
"""

from __future__ import annotations

import numbers
from collections import namedtuple

import numpy as np

__all__ = ["Fields"]

_KINDS = ("state", "output", "input", "param")


class Fields:
    """An ordered layout of named contiguous fields in one flat float64 array.

    Args:
        owner: what the layout describes, for messages ("ImpedanceEstimator state").
        *fields: ``(name, size)`` pairs, in array order.
        **more: further ``name=size`` fields after those (keyword order is kept).

    Sizes: an int >= 0, a nested :class:`Fields`, ``None`` (variable: given per
    instance), a count name (``"w"``, ``"n"``) or a product of names and ints
    (``("n", "w")``, ``"n*w"``): sized by the instance's counts (:meth:`resolve`).
    """

    __slots__ = ("owner", "_names", "_sizes", "_offsets", "_at", "_shapes")

    def __init__(self, owner: str, *fields: tuple[str, int | Fields | None], **more: int | Fields | None):
        if not isinstance(owner, str) or not owner:
            raise ValueError(f"Fields owner must be a non-empty string, got {owner!r}")
        self.owner = owner
        pairs = list(fields) + list(more.items())
        names: list[str] = []
        sizes: list[int | Fields | None] = []
        shapes: dict[str, tuple] = {}
        for pair in pairs:
            if not (isinstance(pair, tuple) and len(pair) == 2):
                raise ValueError(f"{owner}: a field is a (name, size) pair, got {pair!r}")
            name, size = pair
            if not isinstance(name, str) or not name.isidentifier():
                raise ValueError(f"{owner}: field names are identifiers, got {name!r}")
            if name in names:
                raise ValueError(f"{owner}: field {name!r} appears twice")
            if isinstance(size, (tuple, str)) and len(_factors(size)) > 1:
                shapes[name] = _factors(size)
            if not isinstance(size, Fields) and size is not None:
                size = _size_expression(owner, name, size)
            names.append(name)
            sizes.append(size)
        self._names = tuple(names)
        self._sizes = tuple(sizes)
        offsets: dict[str, int | None] = {}
        at: int | None = 0
        for name, size in zip(names, sizes):
            offsets[name] = at
            width = _width(size)
            at = None if at is None or width is None else at + width
        self._offsets = offsets
        self._at = None
        self._shapes = shapes

    # -- the layout ------------------------------------------------------------------

    @property
    def names(self) -> tuple[str, ...]:
        return self._names

    def sizes(self) -> dict[str, int | None]:
        """``{field: size}`` in order (``None`` for a variable or count-sized field; a nested record's total)."""
        return {n: _width(s) for n, s in zip(self._names, self._sizes)}

    @property
    def size(self) -> int:
        """Total number of values; ValueError if a field is variable or sized by a count."""
        variable = [n for n, s in zip(self._names, self._sizes) if _width(s) is None]
        if variable:
            raise ValueError(f"{self.owner}: the size is not fixed (variable field {variable[0]!r})")
        return sum(_width(s) for s in self._sizes)

    @property
    def counts(self) -> tuple[str, ...]:
        """The count names the sizes use (``("n", "w")``), nested records included, in first-use order."""
        found: list[str] = []
        for size in self._sizes:
            names = size.counts if isinstance(size, Fields) else size if isinstance(size, tuple) else ()
            found += [n for n in names if isinstance(n, str) and n not in found]
        return tuple(found)

    def resolve(self, **counts: int) -> Fields:
        """The layout with every count-sized field given its size; a variable (None) field takes
        ``counts[field name]`` when given. ValueError for a missing or bad count."""
        for name, value in counts.items():
            if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < 0:
                raise ValueError(f"{self.owner}: count {name!r} must be an int >= 0, got {value!r}")
        pairs = []
        for name, size in zip(self._names, self._sizes):
            if isinstance(size, Fields):
                size = size.resolve(**counts)
            elif isinstance(size, tuple):
                missing = [f for f in size if isinstance(f, str) and f not in counts]
                if missing:
                    raise ValueError(f"{self.owner}: field {name!r} is sized by {_show_size(size)}; "
                                     f"give the count {missing[0]!r}")
                size = int(np.prod([counts[f] if isinstance(f, str) else f for f in size], dtype=np.int64))
            elif size is None and name in counts:
                size = int(counts[name])
            pairs.append((name, size))
        return Fields(self.owner, *pairs)

    @property
    def at(self):
        """The constant offsets by name, as a namedtuple (nested records: a namedtuple with ``start``).

        Only fields whose offset is a constant are in it; the others are in :meth:`header`.
        """
        if self._at is None:
            self._at = self._offsets_tuple(0)
        return self._at

    def _offsets_tuple(self, base: int):
        names, values = [], []
        for name, size in zip(self._names, self._sizes):
            off = self._offsets[name]
            if off is None:
                continue
            if isinstance(size, Fields):
                if "start" in size._names:
                    raise ValueError(f"{self.owner}: nested record {name!r} has a field 'start', the name of "
                                     "the record's own offset in .at")
                names.append(name)
                values.append(size._nested_tuple(base + off))
            else:
                names.append(name)
                values.append(base + off)
        return namedtuple(_type_name(self.owner), names)(*values)

    def _nested_tuple(self, start: int):
        inner = self._offsets_tuple(start)
        return namedtuple(_type_name(self.owner), ("start", *inner._fields))(start, *inner)

    @classmethod
    def headed(cls, owner: str, *fields, name: str = "at") -> Fields:
        """A layout that starts with its own header: field ``name``, the record of the bases of the
        fields whose offset depends on the instance (:meth:`header`), then ``fields``. Pack the header
        with :meth:`bases` of the result; the kernel reads ``p[_P.at.<field>]``."""
        body = cls(owner, *fields)
        return cls(owner, (name, body.header(f"{owner} bases")), *fields)

    def linear(self, count: str = "w"):
        """Bases that are linear in one count, as two namedtuples of compile-time constants
        ``(constant, per_count)``: field f starts at ``constant.f + per_count.f * count`` (e.g. the
        width w a kernel reads from ``y.size``). Fields after one whose size is not linear in the
        count (a product of counts, a variable size) are not in them (use :meth:`header`)."""
        names, const, coef = [], [], []
        a, b = 0, 0
        for name, size in zip(self._names, self._sizes):
            names.append(name)
            const.append(a)
            coef.append(b)
            if isinstance(size, int):
                a += size
            elif isinstance(size, tuple) and all(f == count or not isinstance(f, str) for f in size) \
                    and sum(f == count for f in size) == 1:
                b += int(np.prod([f for f in size if not isinstance(f, str)]))
            elif isinstance(size, Fields) and _width(size) is not None:
                a += size.size
            else:
                break
        kind = _type_name(self.owner)
        return (namedtuple(kind + "_base", names)(*const), namedtuple(kind + "_per_" + count, names)(*coef))

    @property
    def strides(self):
        """The row strides of fields declared with a shape (``("K", (3, 3))``: 3; ``(5, "sections")``:
        none, its rows are counted), as a namedtuple: row r of field f starts at ``at.f + r * strides.f``."""
        names, values = [], []
        for name, shape in self._shapes.items():
            trailing = shape[1:]
            if all(not isinstance(f, str) for f in trailing):
                names.append(name)
                values.append(int(np.prod(trailing)))
        return namedtuple(_type_name(self.owner) + "_strides", names)(*values)

    def header(self, owner: str | None = None) -> Fields:
        """The record of this layout's instance-dependent bases: one value per field whose offset is not a
        constant (a field after a count-sized or variable one), named as the field. Nest it in the
        kernel parameters and pack it with :meth:`bases`."""
        names = [n for n in self._names if self._offsets[n] is None]
        return Fields(owner or f"{self.owner} bases", *((n, 1) for n in names))

    def bases(self, **counts: int) -> np.ndarray:
        """The values of :meth:`header` for these counts: the offset of each field listed there."""
        concrete = self.resolve(**counts)
        return np.array([float(concrete._offset(n)) for n in self._names if self._offsets[n] is None])

    def size_of(self, name: str, **counts: int) -> int:
        """The number of values of field ``name`` for these counts."""
        width = _width(self.resolve(**counts)._resolve(name)[1])
        if width is None:
            raise ValueError(f"{self.owner}: field {name!r} has a variable size; give it as a count")
        return width

    def offset(self, name: str, *more: str):
        """The offset of field ``name`` (``"a.b"`` inside a nested record), or a tuple of several.

        Raises ValueError for an unknown field or one that follows a variable field.
        """
        if more:
            return tuple(self._offset(n) for n in (name, *more))
        return self._offset(name)

    def end(self, name: str) -> int:
        """``offset(name) + size of name``: where the next field starts."""
        off = self._offset(name)
        head, _, _ = name.partition(".")
        size = self._resolve(name)[1]
        width = _width(size)
        if width is None:
            raise ValueError(f"{self.owner}: field {head!r} has a variable size, so its end is not a constant")
        return off + width

    def _resolve(self, name: str):
        head, dot, rest = name.partition(".")
        if head not in self._offsets:
            raise ValueError(f"{self.owner}: unknown field {head!r}; fields: {list(self._names)}")
        size = self._sizes[self._names.index(head)]
        if dot:
            if not isinstance(size, Fields):
                raise ValueError(f"{self.owner}: field {head!r} is not a nested record, so {name!r} does not exist")
            return size._resolve(rest)
        return head, size

    def _offset(self, name: str) -> int:
        if not isinstance(name, str):
            raise ValueError(f"{self.owner}: a field name is a string, got {name!r}")
        head, dot, rest = name.partition(".")
        self._resolve(name)
        off = self._offsets[head]
        if off is None:
            raise ValueError(f"{self.owner}: field {head!r} follows a variable-size field, so its offset is not a "
                             "constant; compute it in the kernel from the sizes in p")
        if dot:
            off += self._sizes[self._names.index(head)]._offset(rest)
        return off

    # -- declarations and their check ---------------------------------------------

    def check(self, block, kind: str, *, dims: dict | None = None, **variable: int) -> None:
        """ValueError unless ``block`` declared exactly these fields (names, order, sizes) as ``kind``.

        kind: ``"state"``, ``"output"``, ``"input"`` or ``"param"`` (declared parameters, for
        blocks whose kernel sees them concatenated). ``variable``: sizes of variable fields to
        check too (others are accepted at any size). ``dims``: check count-sized fields at
        those counts (without, they are accepted at any size).
        """
        if dims:
            return self.resolve(**{n: c for n, c in dims.items() if n in self.counts}).check(block, kind, **variable)
        if kind not in _KINDS:
            raise ValueError(f"Fields.check: kind must be one of {_KINDS}, got {kind!r}")
        who = type(block).__name__
        declared = _declared(block, kind)
        for name, size in variable.items():
            if name not in self._names:
                raise ValueError(f"{self.owner}: unknown field {name!r}; fields: {list(self._names)}")
            fixed = _width(self._sizes[self._names.index(name)])
            if fixed is not None and size != fixed:
                raise ValueError(f"{who}: {kind} {name!r} has the fixed size {fixed} in the kernel layout "
                                 f"({self.owner}), not {size}")
        names = [n for n, _ in declared]
        for i, (field, size) in enumerate(zip(self._names, self._sizes)):
            if i >= len(declared):
                raise ValueError(f"{who}: {kind} {field!r} of the kernel layout ({self.owner}) is not declared; "
                                 f"declared {kind}s: {names}")
            name, width = declared[i]
            if name != field:
                where = f"declared at position {names.index(field)}" if field in names else "not declared"
                raise ValueError(f"{who}: {kind} {field!r} is at position {i} of the kernel layout ({self.owner}) "
                                 f"but {where}; position {i} holds {name!r}. Declared order: {names}; layout order: "
                                 f"{list(self._names)}")
            expected = variable.get(field, _width(size))
            if expected is not None and width != expected:
                raise ValueError(f"{who}: {kind} {field!r} has {width} values but the kernel layout ({self.owner}) "
                                 f"gives it {expected}")
        if len(declared) > len(self._names):
            extra = names[len(self._names):]
            raise ValueError(f"{who}: {kind} {extra[0]!r} is declared but not in the kernel layout ({self.owner}); "
                             f"layout: {list(self._names)}")

    def declare_states(self, block, *, nonfinite=(), dims: dict | None = None, **initial) -> None:
        """Declare every field as a state of ``block``, in layout order, then :meth:`check` them.

        ``initial``: the initial value of each field (a scalar fills a fixed-size field);
        ``nonfinite``: names of states declared ``finite=False``; ``dims``: the sizes of
        count-sized fields (:meth:`resolve`).
        """
        if dims or self.counts:
            return self.resolve(**(dims or {})).declare_states(block, nonfinite=nonfinite, **initial)
        missing = [n for n in self._names if n not in initial]
        unknown = [n for n in initial if n not in self._names]
        who = type(block).__name__
        if missing or unknown:
            bad = f"no initial value for state {missing[0]!r}" if missing else f"unknown state {unknown[0]!r}"
            raise ValueError(f"{who}: {bad} of the kernel layout ({self.owner}); fields: {list(self._names)}")
        for name in nonfinite:
            if name not in self._names:
                raise ValueError(f"{who}: nonfinite names unknown state {name!r}; fields: {list(self._names)}")
        for name, size in zip(self._names, self._sizes):
            value = np.asarray(initial[name], dtype=np.float64)
            width = _width(size)
            if value.ndim == 0 and width is not None and width != 1:
                value = np.full(width, float(value))
            block.declare_state(name, value, finite=name not in nonfinite)
        self.check(block, "state")

    def declare_outputs(self, block, *, sizes=None, units=None, nonfinite=(), dims: dict | None = None) -> None:
        """Declare every field as an output port of ``block`` (its size the width), in layout order.

        ``sizes``: ``{name: width}`` of variable fields (a variable field not given is
        inherited, width None); ``units``: ``{name: unit}``; ``nonfinite``: names declared
        ``finite=False``; ``dims``: sizes of count-sized fields (a field sized by a count
        not given, such as ``"w"``, is inherited).
        """
        if self.counts:
            return self._partial(dims).declare_outputs(block, sizes=sizes, units=units, nonfinite=nonfinite)
        sizes = dict(sizes or {})
        units = dict(units or {})
        who = type(block).__name__
        for name in list(sizes) + list(units) + list(nonfinite):
            if name not in self._names:
                raise ValueError(f"{who}: unknown output {name!r} of the kernel layout ({self.owner}); "
                                 f"fields: {list(self._names)}")
        for name, size in zip(self._names, self._sizes):
            width = sizes.get(name, _width(size))
            block.declare_output(name, width, units.get(name), finite=name not in nonfinite)
        self.check(block, "output", **{n: w for n, w in sizes.items() if w is not None})

    def declare_inputs(self, block, *, units=None, dims: dict | None = None) -> None:
        """Declare every field as an input port of ``block`` (its size the width, ``None`` inherited), in order.

        ``dims``: sizes of count-sized fields; one not given (such as ``"w"``) is inherited.
        """
        if self.counts:
            return self._partial(dims).declare_inputs(block, units=units)
        units = dict(units or {})
        for name in units:
            if name not in self._names:
                raise ValueError(f"{type(block).__name__}: unknown input {name!r} of the kernel layout "
                                 f"({self.owner}); fields: {list(self._names)}")
        for name, size in zip(self._names, self._sizes):
            block.declare_input(name, _width(size), units.get(name))
        self.check(block, "input")

    def _partial(self, dims: dict | None) -> Fields:
        """The layout with the given counts resolved and fields of other counts variable (None)."""
        counts = dict(dims or {})
        pairs = []
        for name, size in zip(self._names, self._sizes):
            if isinstance(size, tuple):
                known = all(not isinstance(f, str) or f in counts for f in size)
                size = int(np.prod([counts.get(f, f) if isinstance(f, str) else f for f in size])) if known else None
            elif isinstance(size, Fields) and size.counts:
                size = size.resolve(**counts) if all(c in counts for c in size.counts) else None
            pairs.append((name, size))
        return Fields(self.owner, *pairs)

    # -- packing and reading --------------------------------------------------------

    def pack(self, *, dims: dict | None = None, **values) -> np.ndarray:
        """The flat float64 array of every field's value in layout order; sizes are checked by name.

        ``dims``: sizes of count-sized fields (without, they take any size).
        """
        if dims or self.counts:
            return self._partial(dims).pack(**values)
        missing = [n for n in self._names if n not in values]
        unknown = [n for n in values if n not in self._names]
        if missing:
            raise ValueError(f"{self.owner}: no value for field {missing[0]!r}; fields: {list(self._names)}")
        if unknown:
            raise ValueError(f"{self.owner}: unknown field {unknown[0]!r}; fields: {list(self._names)}")
        parts = []
        for name, size in zip(self._names, self._sizes):
            arr = np.ravel(np.asarray(values[name], dtype=np.float64))
            width = _width(size)
            if width is not None and arr.size != width:
                raise ValueError(f"{self.owner}: field {name!r} takes {width} values, got {arr.size}")
            parts.append(arr)
        return np.concatenate(parts) if parts else np.zeros(0)

    def split(self, array, *, dims: dict | None = None, **variable: int) -> dict[str, np.ndarray]:
        """``{field: view}`` of a flat array laid out like this (variable sizes given by name)."""
        if dims or self.counts:
            return self.resolve(**(dims or {})).split(array, **variable)
        arr = np.asarray(array).ravel()
        out, at = {}, 0
        for name, size in zip(self._names, self._sizes):
            width = variable.get(name, _width(size))
            if width is None:
                raise ValueError(f"{self.owner}: give the size of variable field {name!r}")
            out[name] = arr[at:at + width]
            at += width
        if at != arr.size:
            raise ValueError(f"{self.owner}: the layout holds {at} values, the array {arr.size}")
        return out

    def __len__(self) -> int:
        return len(self._names)

    def __repr__(self) -> str:
        body = ", ".join(f"{n}={_show_size(s)}" for n, s in zip(self._names, self._sizes))
        return f"Fields({self.owner!r}: {body})"


def _width(size) -> int | None:
    """The number of values of a size: None while it is variable or sized by a count."""
    if isinstance(size, Fields):
        return None if any(_width(s) is None for s in size._sizes) else size.size
    if isinstance(size, tuple):
        return None
    return size


def _factors(size) -> tuple:
    if isinstance(size, str):
        return tuple(int(f.strip()) if f.strip().isdigit() else f.strip() for f in size.split("*"))
    return tuple(size)


def _size_expression(owner: str, name: str, size):
    """An int, or a count expression as a tuple of factors (count names and ints)."""
    if isinstance(size, str):
        size = tuple(f.strip() for f in size.split("*"))
        size = tuple(int(f) if f.isdigit() else f for f in size)
    factors = size if isinstance(size, tuple) else (size,)
    ok = bool(factors) and all(
        (isinstance(f, str) and f.isidentifier())
        or (isinstance(f, numbers.Integral) and not isinstance(f, bool) and f >= 0) for f in factors)
    if not ok:
        raise ValueError(f"{owner}: size of field {name!r} must be an int >= 0, a Fields, None, a count name "
                         f"('w', 'n') or a product of them ('n*w', ('n', 'w')), got {size!r}")
    if all(not isinstance(f, str) for f in factors):
        return int(np.prod(factors, dtype=np.int64))
    return tuple(f if isinstance(f, str) else int(f) for f in factors)


def _show_size(size) -> str:
    if size is None:
        return "?"
    if isinstance(size, tuple):
        return "*".join(str(f) for f in size)
    return str(_width(size)) if _width(size) is not None else repr(size)


def _type_name(owner: str) -> str:
    name = "".join(c if c.isalnum() else "_" for c in owner).strip("_") or "Offsets"
    return name if name[0].isalpha() else "F_" + name


def _declared(block, kind: str) -> list[tuple[str, int | None]]:
    if kind == "state":
        return [(n, int(np.asarray(v).size)) for n, v in block.states.items()]
    if kind == "param":
        return [(n, int(np.asarray(v).size)) for n, v in block.params.items()]
    ports = block.outputs if kind == "output" else block.inputs
    return [(n, port.width) for n, port in ports.items()]
