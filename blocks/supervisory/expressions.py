"""The expression language of a state machine: coefficients (:class:`Sym`, arithmetic of named parameters
and the period, evaluated when the block packs its parameters), vectors affine in the signal vector z
(:class:`Expr`), their norms (:class:`Norm`) and guards (:class:`Condition` of :class:`Atom` s); see the
package docstring of :mod:`palpate.blocks.supervisory`."""

from __future__ import annotations

import numbers
from dataclasses import dataclass

import numpy as np

__all__ = ["Sym", "Expr", "Norm", "Atom", "Condition", "concat"]

# ----------------------------------------------------------------------------
# symbolic coefficients: arithmetic of named parameters, evaluated in pack_params


class Sym:
    """A scalar coefficient: a number, a parameter entry, the period T, or arithmetic of them.

    Evaluated in Python when the block packs its parameters (never per tick), so any
    ``+ - * /`` of parameters is allowed.
    """

    __slots__ = ("op", "a", "b")

    def __init__(self, op, a=None, b=None):
        self.op, self.a, self.b = op, a, b

    def evaluate(self, values: dict, period: float) -> float:
        op = self.op
        if op == "p":
            return float(values[self.a][self.b])
        if op == "T":
            return period
        a = _ev(self.a, values, period)
        b = _ev(self.b, values, period)
        if op == "+":
            return a + b
        if op == "-":
            return a - b
        if op == "*":
            return a * b
        return a / b

    # arithmetic with numbers and other Syms (an Expr operand is left to Expr's operators)
    def __add__(self, other):
        return _cadd(self, other) if _is_coef(other) else NotImplemented

    __radd__ = __add__

    def __sub__(self, other):
        return _cadd(self, _cneg(other)) if _is_coef(other) else NotImplemented

    def __rsub__(self, other):
        return _cadd(other, _cneg(self)) if _is_coef(other) else NotImplemented

    def __mul__(self, other):
        return _cmul(self, other) if _is_coef(other) else NotImplemented

    __rmul__ = __mul__

    def __truediv__(self, other):
        return _cdiv(self, other) if _is_coef(other) else NotImplemented

    def __rtruediv__(self, other):
        return _cdiv(other, self) if _is_coef(other) else NotImplemented

    def __neg__(self):
        return _cneg(self)

    def params(self) -> set:
        out = set()
        for v in (self.a, self.b):
            if isinstance(v, Sym):
                out |= v.params()
        if self.op == "p":
            out.add(self.a)
        return out

    def __repr__(self):
        if self.op == "p":
            return f"{self.a}[{self.b}]"
        if self.op == "T":
            return "T"
        return f"({self.a!r} {self.op} {self.b!r})"


def _ev(c, values, period):
    return c.evaluate(values, period) if isinstance(c, Sym) else float(c)


def _is_coef(c) -> bool:
    return isinstance(c, Sym) or (isinstance(c, numbers.Real) and not isinstance(c, bool))


def _cadd(a, b):
    if not isinstance(a, Sym) and not isinstance(b, Sym):
        return float(a) + float(b)
    if not isinstance(a, Sym) and a == 0:
        return b
    if not isinstance(b, Sym) and b == 0:
        return a
    return Sym("+", a, b)


def _cmul(a, b):
    if not isinstance(a, Sym) and not isinstance(b, Sym):
        return float(a) * float(b)
    if not isinstance(a, Sym) and a == 1:
        return b
    if not isinstance(b, Sym) and b == 1:
        return a
    return Sym("*", a, b)


def _cdiv(a, b):
    if not isinstance(a, Sym) and not isinstance(b, Sym):
        if float(b) == 0.0:
            raise ValueError(f"a StateMachine expression divides {float(a)!r} by zero")
        return float(a) / float(b)
    return Sym("/", a, b)


def _cneg(a):
    return -float(a) if not isinstance(a, Sym) else Sym("*", -1.0, a)


# ----------------------------------------------------------------------------
# affine expressions of z

ONE, TIME, CLOCK = ("one",), ("t",), ("clock",)


class Expr:
    """A vector (``width`` rows) affine in the machine's signal vector z.

    Made by :class:`Machine` (``input``, ``register``, ``param``, ``time``,
    ``dwell``, ``clock``, ``sin``, ``cos``, ``const``) and combined with ``+ - *
    /``, unary ``-``, indexing and slicing, ``@`` with a numeric matrix,
    :meth:`dot`, :meth:`sum`, :func:`concat`. A product is allowed when one
    factor is constant (numbers, parameters, T); signal times signal is not affine
    and raises ValueError. Comparisons give a :class:`Condition` (a vector
    comparison is the AND of its rows); :meth:`norm` and ``abs`` give a norm to
    compare.
    """

    __array_ufunc__ = None  # numpy defers to our operators (array @ expr, array * expr)

    def __init__(self, machine: "Machine", width: int, terms: dict):
        self.machine = machine
        self.width = int(width)
        self.terms = terms  # {(row, column key): coefficient (float or Sym)}

    # -- construction helpers --------------------------------------------------

    def _coerce(self, other, width=None) -> "Expr":
        return _as_expr(self.machine, other, self.width if width is None else width)

    @property
    def is_constant(self) -> bool:
        """True when only the constant column (numbers, parameters, T) appears."""
        return all(col == ONE for (_, col) in self.terms)

    def _broadcast(self, width: int) -> "Expr":
        if self.width == width:
            return self
        if self.width != 1:
            raise ValueError(f"cannot broadcast an expression of width {self.width} to width {width}")
        return Expr(self.machine, width, {(i, col): c for (_, col), c in self.terms.items() for i in range(width)})

    # -- arithmetic -----------------------------------------------------------------

    def __add__(self, other):
        other = self._coerce(other)
        w = _common_width(self.width, other.width)
        a, b = self._broadcast(w), other._broadcast(w)
        terms = dict(a.terms)
        for key, c in b.terms.items():
            terms[key] = _cadd(terms[key], c) if key in terms else c
        return Expr(self.machine, w, terms)

    __radd__ = __add__

    def __neg__(self):
        return Expr(self.machine, self.width, {k: _cneg(c) for k, c in self.terms.items()})

    def __sub__(self, other):
        return self + (-self._coerce(other))

    def __rsub__(self, other):
        return self._coerce(other) + (-self)

    def __mul__(self, other):
        if _is_coef(other):
            return Expr(self.machine, self.width, {k: _cmul(c, other) for k, c in self.terms.items()})
        other = self._coerce(other)
        w = _common_width(self.width, other.width)
        a, b = self._broadcast(w), other._broadcast(w)
        if not (a.is_constant or b.is_constant):
            raise ValueError("the product of two signals is not affine; one factor must be constant "
                             "(numbers, parameters, the period)")
        const, var = (a, b) if a.is_constant else (b, a)
        factor = [0.0] * w
        for (i, _), c in const.terms.items():
            factor[i] = _cadd(factor[i], c)
        terms = {}
        for (i, col), c in var.terms.items():
            terms[(i, col)] = _cmul(factor[i], c)
        return Expr(self.machine, w, terms)

    __rmul__ = __mul__

    def __truediv__(self, other):
        if _is_coef(other):
            return Expr(self.machine, self.width, {k: _cdiv(c, other) for k, c in self.terms.items()})
        other = self._coerce(other)
        if not other.is_constant:
            raise ValueError("division by a signal is not affine; divide by a constant")
        w = _common_width(self.width, other.width)
        a, b = self._broadcast(w), other._broadcast(w)
        divisor = [0.0] * w
        for (i, _), c in b.terms.items():
            divisor[i] = _cadd(divisor[i], c)
        return Expr(self.machine, w, {(i, col): _cdiv(c, divisor[i]) for (i, col), c in a.terms.items()})

    def __getitem__(self, index):
        rows = list(range(self.width))[index] if isinstance(index, slice) else np.atleast_1d(index).tolist()
        for r in rows:
            if isinstance(r, bool) or not isinstance(r, numbers.Integral) or not -self.width <= r < self.width:
                raise ValueError(f"row {r!r} out of range for an expression of width {self.width}")
        rows = [r % self.width for r in rows]
        terms = {}
        for new, old in enumerate(rows):
            for (i, col), c in self.terms.items():
                if i == old:
                    terms[(new, col)] = c
        return Expr(self.machine, len(rows), terms)

    def __matmul__(self, other):
        raise ValueError("write matrix @ expr (a numeric matrix on the left)")

    def __rmatmul__(self, matrix):
        M = np.asarray(matrix, dtype=object)
        if M.ndim == 1:
            M = M.reshape(1, -1)
        if M.ndim != 2 or M.shape[1] != self.width:
            raise ValueError(f"matrix of shape {M.shape} cannot multiply an expression of width {self.width}")
        out = Expr(self.machine, M.shape[0], {})
        for i in range(M.shape[0]):
            for j in range(M.shape[1]):
                c = M[i, j]
                if not _is_coef(c):
                    c = float(c)
                if not isinstance(c, Sym) and c == 0.0:
                    continue
                for (r, col), v in self.terms.items():
                    if r == j:
                        key = (i, col)
                        term = _cmul(c, v)
                        out.terms[key] = _cadd(out.terms[key], term) if key in out.terms else term
        return out

    def dot(self, vector) -> "Expr":
        """``sum_i vector_i self_i`` (width 1); ``vector`` numbers, Syms or a constant Expr."""
        if isinstance(vector, Expr):
            return (self * vector).sum()
        v = list(np.ravel(np.asarray(vector, dtype=object)))
        if len(v) != self.width:
            raise ValueError(f"dot: vector of {len(v)} entries for an expression of width {self.width}")
        return np.array([v], dtype=object) @ self

    def sum(self) -> "Expr":
        return np.ones((1, self.width)) @ self

    def norm(self) -> "Norm":
        """The Euclidean norm ``||self||`` to compare with a constant."""
        return Norm(self)

    def __abs__(self):
        return Norm(self)

    # -- comparisons ------------------------------------------------------------------

    def _compare(self, other, op):
        diff = self - self._coerce(other)
        atoms = [Atom("lin", op, diff[i], 0.0) for i in range(diff.width)]
        return Condition([tuple(atoms)])

    def __gt__(self, other):
        return self._compare(other, ">")

    def __ge__(self, other):
        return self._compare(other, ">=")

    def __lt__(self, other):
        return self._compare(other, "<")

    def __le__(self, other):
        return self._compare(other, "<=")

    def __bool__(self):
        raise TypeError("an Expr has no truth value; combine conditions with &, | and ~ (not and/or, "
                        "no chained comparisons)")

    __hash__ = object.__hash__

    def __repr__(self):
        return f"<Expr width {self.width}, {len(self.terms)} terms>"


def _common_width(a: int, b: int) -> int:
    if a == b or b == 1:
        return a
    if a == 1:
        return b
    raise ValueError(f"expressions of widths {a} and {b} do not combine (widths must match or one be 1)")


def _as_expr(machine, value, width) -> Expr:
    if isinstance(value, Expr):
        if value.machine is not machine:
            raise ValueError("an expression of another Machine")
        return value
    if isinstance(value, Norm):
        raise ValueError("a norm can only be compared with a constant")
    if _is_coef(value):
        return Expr(machine, 1, {(0, ONE): value})
    arr = np.ravel(np.asarray(value, dtype=object))
    if arr.size == 0:
        raise ValueError("an empty array is not an expression")
    terms = {}
    for i, c in enumerate(arr):
        if not _is_coef(c):
            try:
                c = float(c)
            except (TypeError, ValueError):
                raise ValueError(f"{value!r} is not a number, array or expression") from None
        terms[(i, ONE)] = c
    return Expr(machine, arr.size, terms)


def concat(*parts) -> Expr:
    """Stack expressions (or numbers) into one vector."""
    exprs = [p for p in parts if isinstance(p, Expr)]
    if not exprs:
        raise ValueError("concat needs at least one Expr")
    machine = exprs[0].machine
    terms, row = {}, 0
    for part in parts:
        e = _as_expr(machine, part, 1)
        for (i, col), c in e.terms.items():
            terms[(row + i, col)] = c
        row += e.width
    return Expr(machine, row, terms)


class Norm:
    """``||expr||_2``, compared with a constant to make a norm atom."""

    def __init__(self, expr: Expr):
        self.expr = expr

    def _compare(self, other, op):
        if isinstance(other, Expr):
            if not other.is_constant or other.width != 1:
                raise ValueError("a norm is compared with a scalar constant (number, parameter)")
            c = 0.0
            for v in other.terms.values():
                c = _cadd(c, v)
        elif _is_coef(other):
            c = other
        else:
            raise ValueError("a norm is compared with a scalar constant (number, parameter)")
        return Condition([(Atom("norm", op, self.expr, c),)])

    def __gt__(self, other):
        return self._compare(other, ">")

    def __ge__(self, other):
        return self._compare(other, ">=")

    def __lt__(self, other):
        return self._compare(other, "<")

    def __le__(self, other):
        return self._compare(other, "<=")

    def __bool__(self):
        raise TypeError("a Norm has no truth value; compare it with a constant")


_NEGATE = {">": "<=", ">=": "<", "<": ">=", "<=": ">"}
_OPS = {">": 0, ">=": 1, "<": 2, "<=": 3}


@dataclass(frozen=True)
class Atom:
    kind: str  # "lin": expr (width 1) op 0; "norm": ||expr|| op threshold
    op: str
    expr: Expr
    threshold: object

    def negated(self) -> "Atom":
        return Atom(self.kind, _NEGATE[self.op], self.expr, self.threshold)


class Condition:
    """A guard in disjunctive normal form: OR of ANDs of atoms. ``&``, ``|``, ``~`` combine."""

    def __init__(self, clauses):
        self.clauses = [tuple(c) for c in clauses]

    @staticmethod
    def always() -> "Condition":
        return Condition([()])

    def __and__(self, other):
        other = _as_condition(other)
        return Condition([a + b for a in self.clauses for b in other.clauses])

    __rand__ = __and__

    def __or__(self, other):
        other = _as_condition(other)
        return Condition(self.clauses + other.clauses)

    __ror__ = __or__

    def __invert__(self):
        result = Condition([()])  # AND over clauses of (OR of negated atoms)
        for clause in self.clauses:
            if not clause:
                return Condition([])  # not(always) = never
            result = result & Condition([(a.negated(),) for a in clause])
        return result

    def __bool__(self):
        raise TypeError("a Condition has no truth value; combine with &, | and ~")

    def __repr__(self):
        return f"<Condition: {len(self.clauses)} clause(s)>"


def _as_condition(c) -> Condition:
    if isinstance(c, Condition):
        return c
    if c is True or c is None:
        return Condition.always()
    if c is False:
        return Condition([])
    raise ValueError(f"expected a Condition (a comparison of expressions), got {c!r}")


