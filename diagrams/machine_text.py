"""A state machine's description as data, its expressions in text: :func:`machine_to_dict`, :func:`machine_from_dict`.

Uses only the public API of :mod:`palpate.blocks.supervisory` (``Machine``,
``Expr``, ``Condition``, ``Sym`` and what their methods return).

An expression of width w is a list of w rows; a row is a sum of terms
``COEFFICIENT * COLUMN`` (``"0"`` for a row with no terms), where a column is
``input.NAME[i]``, ``register.NAME[i]``, ``one`` (the constant 1), ``time`` (the
time in the mode, s), ``clock`` (``k dt``, s), ``sin(j)`` or ``cos(j)``, and a
coefficient is a number, ``param.NAME[i]``, ``T`` (the period) or
``(A op B)`` of coefficients with op one of ``+ - * /``::

    "1.0 * input.f[0] + (-1.0 * param.f_on[0]) * one"

A guard is a list of clauses (OR) of atoms (AND): ``"ROW > 0.0"`` (ops
``> >= < <=``) or ``"norm([ROW, ROW, ...]) >= COEFFICIENT"``. The text gives
back the very terms and coefficients, in their order, so a machine read back
packs the same tables bit for bit.
"""

from __future__ import annotations

import ast
import dataclasses
import math
import numbers

from .errors import DiagramError

_OPS = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/"}
_COMPARE = {ast.Gt: ">", ast.GtE: ">=", ast.Lt: "<", ast.LtE: "<="}


def _columns(m) -> dict:
    """Every column key the machine's expressions can hold -> its text."""
    text = {}

    def key_of(expr):
        return [col for (_, col) in expr.terms]

    for name, width in m.inputs.items():
        for i, col in enumerate(key_of(m.input(name))):
            text[col] = f"input.{name}[{i}]"
    for name, width in m.registers.items():
        for i, col in enumerate(key_of(m.register(name))):
            text[col] = f"register.{name}[{i}]"
    text[key_of(m.const(1.0))[0]] = "one"
    text[key_of(m.time)[0]] = "time"
    text[key_of(m.clock)[0]] = "clock"
    for j in range(m.frequencies.size):
        text[key_of(m.sin(j))[0]] = f"sin({j})"
        text[key_of(m.cos(j))[0]] = f"cos({j})"
    return text


def _number(c) -> str:
    if isinstance(c, bool):
        raise DiagramError(f"a coefficient is a number, got {c!r}")
    if isinstance(c, numbers.Integral):
        return repr(int(c))
    return repr(float(c))


def coefficient_text(c) -> str:
    from palpate.blocks.supervisory import Sym

    if not isinstance(c, Sym):
        return _number(c)
    if c.op == "p":
        return f"param.{c.a}[{c.b}]"
    if c.op == "T":
        return "T"
    return f"({coefficient_text(c.a)} {c.op} {coefficient_text(c.b)})"


def expr_rows(expr, columns: dict) -> list[str]:
    rows = [[] for _ in range(expr.width)]
    for (i, col), c in expr.terms.items():
        rows[i].append(f"{coefficient_text(c)} * {columns[col]}")
    return [" + ".join(r) if r else "0" for r in rows]


def _atom_text(atom, columns) -> str:
    threshold = coefficient_text(atom.threshold)
    if atom.kind == "lin":
        (row,) = expr_rows(atom.expr, columns)
        return f"{row} {atom.op} {threshold}"
    return f"norm([{', '.join(expr_rows(atom.expr, columns))}]) {atom.op} {threshold}"


def machine_to_dict(m) -> dict:
    """The machine as data: its constructor's values (arrays as numpy arrays, for the file's encoder),
    transitions, per-mode and default outputs."""
    columns = _columns(m)
    return {
        "modes": list(m.modes), "initial": m.initial,
        "inputs": dict(m.inputs), "outputs": dict(m.outputs), "registers": dict(m.registers),
        "register_initial": dict(m.register_initial), "params": dict(m.params), "frequencies": m.frequencies,
        "terminal": list(m.terminal),
        "transitions": [{"name": name, "from": list(srcs), "to": dst,
                         "when": [[_atom_text(a, columns) for a in clause] for clause in cond.clauses],
                         "latch": {reg: expr_rows(e, columns) for reg, e in latches.items()}}
                        for name, srcs, dst, cond, latches in m.transitions],
        "outputs_by_mode": {mode: {out: expr_rows(e, columns) for out, e in outs.items()}
                            for mode, outs in m.mode_outputs.items()},
        "default_outputs": {out: expr_rows(e, columns) for out, e in m.default_outputs.items()},
    }


class _Reader:
    """Text back into the machine's terms and coefficients."""

    def __init__(self, m, where: str):
        from palpate.blocks.supervisory import Expr, Sym

        self.m, self.where, self.Expr, self.Sym = m, where, Expr, Sym
        self.columns = {text: col for col, text in _columns(m).items()}

    def fail(self, text, why):
        raise DiagramError(f"{self.where}: cannot read {text!r}: {why}")

    def parse(self, text: str, mode="eval"):
        try:
            return ast.parse(text, mode="eval").body
        except SyntaxError as exc:
            self.fail(text, exc.msg)

    def coefficient(self, node, text):
        if isinstance(node, ast.Constant) and isinstance(node.value, (int, float)) and not isinstance(node.value, bool):
            return node.value
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub):
            value = self.coefficient(node.operand, text)
            if isinstance(value, self.Sym):
                self.fail(text, "a minus sign applies to numbers only")
            return -value
        if isinstance(node, ast.Name) and node.id in ("inf", "nan"):
            return math.inf if node.id == "inf" else math.nan
        if isinstance(node, ast.Name) and node.id == "T":
            return self.Sym("T")
        if (isinstance(node, ast.Subscript) and isinstance(node.value, ast.Attribute)
                and isinstance(node.value.value, ast.Name) and node.value.value.id == "param"
                and isinstance(node.slice, ast.Constant) and isinstance(node.slice.value, int)):
            name = node.value.attr
            if name != "frequencies" and name not in self.m.params:
                self.fail(text, f"unknown parameter {name!r}; params: {list(self.m.params)}")
            return self.Sym("p", name, node.slice.value)
        if isinstance(node, ast.BinOp) and type(node.op) in _OPS:
            return self.Sym(_OPS[type(node.op)], self.coefficient(node.left, text), self.coefficient(node.right, text))
        self.fail(text, f"{ast.unparse(node)!r} is not a coefficient (number, param.NAME[i], T or (A op B))")

    def row(self, node, text) -> list:
        if isinstance(node, ast.Constant) and node.value == 0 and isinstance(node.value, int):
            return []
        terms = []
        while isinstance(node, ast.BinOp) and isinstance(node.op, ast.Add):
            terms.append(node.right)
            node = node.left
        terms.append(node)
        out = []
        for term in reversed(terms):
            if not (isinstance(term, ast.BinOp) and isinstance(term.op, ast.Mult)):
                self.fail(text, f"{ast.unparse(term)!r} is not COEFFICIENT * COLUMN")
            column = ast.unparse(term.right)
            if column not in self.columns:
                self.fail(text, f"unknown column {column!r}")
            out.append((self.columns[column], self.coefficient(term.left, text)))
        return out

    def expr(self, rows, text_where):
        if not isinstance(rows, list) or not rows or not all(isinstance(r, str) for r in rows):
            raise DiagramError(f"{self.where}: {text_where} must be a list of row texts, got {rows!r}")
        terms = {}
        for i, text in enumerate(rows):
            for col, c in self.row(self.parse(text), text):
                terms[(i, col)] = c
        return self.Expr(self.m, len(rows), terms)

    def atom(self, text, probe):
        node = self.parse(text)
        if not (isinstance(node, ast.Compare) and len(node.ops) == 1 and type(node.ops[0]) in _COMPARE):
            self.fail(text, "an atom is ROW op COEFFICIENT or norm([ROW, ...]) op COEFFICIENT, op one of > >= < <=")
        op = _COMPARE[type(node.ops[0])]
        threshold = self.coefficient(node.comparators[0], text)
        left = node.left
        if isinstance(left, ast.Call) and isinstance(left.func, ast.Name) and left.func.id == "norm":
            if len(left.args) != 1 or not isinstance(left.args[0], ast.List):
                self.fail(text, "norm takes one list of rows")
            terms = {}
            for i, row in enumerate(left.args[0].elts):
                for col, c in self.row(row, text):
                    terms[(i, col)] = c
            expr = self.Expr(self.m, len(left.args[0].elts), terms)
            return dataclasses.replace(probe, kind="norm", op=op, expr=expr, threshold=threshold)
        terms = {(0, col): c for col, c in self.row(left, text)}
        return dataclasses.replace(probe, kind="lin", op=op, expr=self.Expr(self.m, 1, terms), threshold=threshold)


def machine_from_dict(data: dict, where: str = "machine"):
    """The :class:`~palpate.blocks.supervisory.Machine` that :func:`machine_to_dict` described (arrays decoded)."""
    from palpate.blocks.supervisory import Condition, Machine

    if not isinstance(data, dict):
        raise DiagramError(f"{where}: a machine is a table, got {data!r}")
    try:
        m = Machine(modes=data["modes"], initial=data.get("initial"), inputs=data.get("inputs"),
                    outputs=data.get("outputs"), registers=data.get("registers"),
                    register_initial=data.get("register_initial", {}), params=data.get("params", {}),
                    frequencies=data.get("frequencies", ()),
                    terminal=data.get("terminal", ()))
    except KeyError as exc:
        raise DiagramError(f"{where}: a machine needs {exc.args[0]!r}") from None
    except ValueError as exc:
        raise DiagramError(f"{where}: {exc}") from None
    reader = _Reader(m, where)
    probe = (m.time > 0).clauses[0][0]
    try:
        for t in data.get("transitions", []):
            cond = Condition([tuple(reader.atom(a, probe) for a in clause) for clause in t["when"]])
            latch = {reg: reader.expr(rows, f"latch {reg!r}") for reg, rows in t.get("latch", {}).items()}
            m.transition(t["from"], t["to"], when=cond, latch=latch, name=t["name"])
        for out, rows in data.get("default_outputs", {}).items():
            m.output("*", **{out: reader.expr(rows, f"default output {out!r}")})
        for mode, outs in data.get("outputs_by_mode", {}).items():
            for out, rows in outs.items():
                m.output(mode, **{out: reader.expr(rows, f"output {out!r} in {mode!r}")})
    except KeyError as exc:
        raise DiagramError(f"{where}: a transition needs {exc.args[0]!r}") from None
    except ValueError as exc:
        raise DiagramError(f"{where}: {exc}") from None
    return m
