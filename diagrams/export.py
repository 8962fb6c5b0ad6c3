"""Deploying a compiled diagram outside Python: its loop as a C object file and a header.

:func:`export_c` writes ``name.o`` and ``name.h``. The object holds the loop the
simulator runs (``Simulator._loop``: the table loop of its kinds, or the
specialized loop of ``compile(specialize=True)``), taken as numba optimized it
(its LLVM module, the one the in-process machine code was made from), and a
small C API around it, generated here as LLVM IR::

    typedef struct name_state name_state;
    name_state *name_new(void);          /* malloc'd, initialised as name_reset does; NULL if out of memory */
    void name_reset(name_state *s);      /* tick 0, the initial state; parameters keep their values */
    int  name_step(name_state *s, const double *in, double *out);
    const char *name_last_error(const name_state *s);
    void name_free(name_state *s);
    int  name_set_param(name_state *s, const char *param, const double *values, int n);

One ``name_step`` is one ``sim.step()``: the exported inputs are written where
the simulator's ``set_input`` writes them, the loop runs one tick with the same
arguments, and the exported outputs are read from the signals. The code is
compiled for this CPU (``target="host"``, the CPU name and features numba
compiled for) or for any x86-64 (``"generic"``), position-independent, without
fastmath (numba's default), so the outputs are bit-identical to ``sim.step``
for the same inputs. The state struct embeds the flat arrays as the simulator
holds them: the state ``X`` (initial value ``layout.x0``), the packed
parameters ``P`` (``sim.P`` at export), the signals ``S`` and the gather
scratch ``U``; the schedule is a constant table.

``name_step`` returns 0, or 1 when a block asked to stop (``name_last_error``
then names it; further steps go on, as ``sim.step`` does), or -1 when a kernel
raised (``name_last_error`` gives the tick, the exception and the block, or the
blocks whose kernels can raise it), after which the state may be part-way
through that tick and every further step returns -2 until ``name_reset``.

``name_set_param`` writes a declared parameter into ``P`` when its block packs
parameters by plain concatenation (``Block.pack_params`` not overridden): 0 on
success, -1 for an unknown name or a count ``n`` that is not the parameter's
width, -2 for a parameter of a block whose packing runs Python (set it before
export), -3 for a value ``sim.set_param`` refuses (NaN; an infinity where the
parameter is declared finite).

The object needs only libc (malloc, free, memcpy, memset, strcmp, snprintf,
abort) and libm: no libpython, no numba runtime. What the optimized loop still
names of numba's runtime is defined in the object, locally: array allocation
and its destructor call (``NRT_MemInfo_alloc_aligned``, ``NRT_MemInfo_call_dtor``
over malloc and free, with NRT's MemInfo layout; the loop's own arrays are
borrowed views with no reference count), ``NRT_Allocate``/``NRT_Free`` (a
dynamic exception's arguments), and ``numba_attempt_nocopy_reshape`` (a
reshape of a slice), ported step for step and compiled by numba. The Python
C API functions that only numba's boxing of a dynamic exception's arguments
names (a function only a Python caller runs) are defined to abort. Anything
else a kernel needs (``np.linalg``, ``np.random``, ``print``, lists) is refused
with a :class:`~palpate.diagrams.DiagramError` naming the blocks and the
symbols they use; each kind's kernels are compiled on their own to tell which
block uses what, and which can raise which exception. Every global symbol the
object defines starts with ``name_``; the rest is local, so several exported
diagrams link into one program.
"""

from __future__ import annotations

import io
import math
import os
import pickle
import re
import struct
from dataclasses import dataclass
from pathlib import Path

from .errors import DiagramError
from .io import write_atomically, write_text_atomically

# numpy, numba, llvmlite and the blocks are imported where used, so ``palpate export --help`` starts quickly

__all__ = ["export_c", "CExport", "CPort", "CParam", "TARGETS"]

TARGETS = ("host", "generic")
"""``target="host"``: this CPU, as numba compiles for it; ``"generic"``: any x86-64 CPU."""

MESSAGE_BYTES = 512
"""The size of the buffer ``name_last_error`` returns (the message is cut to fit)."""

_LIBM = {
    f + suffix
    for f in ("acos acosh asin asinh atan atan2 atanh cbrt ceil copysign cos cosh erf erfc exp exp2 expm1 fabs "
              "fdim floor fma fmax fmin fmod frexp hypot ilogb ldexp lgamma llrint llround log log10 log1p log2 "
              "logb lrint lround modf nan nearbyint nextafter pow remainder remquo rint round scalbln scalbn sin "
              "sincos sinh sqrt tan tanh tgamma trunc").split()
    for suffix in ("", "f")
}
_LIBC = {"malloc", "free", "memcpy", "memmove", "memset", "strcmp", "snprintf", "abort"}

_C_KEYWORDS = set("""auto break case char const continue default do double else enum extern float for goto if inline
int long register restrict return short signed sizeof static struct switch typedef union unsigned void volatile
while _Alignas _Alignof _Atomic _Bool _Complex _Generic _Imaginary _Noreturn _Static_assert _Thread_local
bool true false alignas alignof static_assert thread_local nullptr typeof constexpr""".split())
_C_IDENTIFIER = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")

# the state struct, in bytes: k, failed flag, the loop's status (4 x int64), the message, then X, P, S, U
_FAILED, _STATUS, _MESSAGE = 8, 16, 48  # k, the tick to run next, at 0
_ARRAYS = _MESSAGE + MESSAGE_BYTES


@dataclass(frozen=True)
class CPort:
    """An exported input or output: its name, where it sits in ``in``/``out`` (values) and its width."""

    name: str
    offset: int
    width: int


@dataclass(frozen=True)
class CParam:
    """A parameter ``"block.param"`` (``width`` declared values) and where it lives in the packed array ``P``.

    settable: its block packs by concatenation, so the parameter is ``P[offset:offset + width]`` and
    ``name_set_param`` writes it; otherwise ``offset`` is where its block's packed values start,
    ``packed`` how many there are, and the packing (a discretization, reciprocals) runs in Python.
    """

    name: str
    offset: int
    width: int
    settable: bool
    finite: bool
    packed: int = 0


@dataclass(frozen=True)
class CExport:
    """What :func:`export_c` wrote: the object and header paths and the C interface they describe."""

    name: str
    object_path: Path
    header_path: Path
    target: str
    cpu: str
    dt: float
    inputs: tuple[CPort, ...]
    outputs: tuple[CPort, ...]
    params: tuple[CParam, ...]

    @property
    def n_inputs(self) -> int:
        return sum(p.width for p in self.inputs)

    @property
    def n_outputs(self) -> int:
        return sum(p.width for p in self.outputs)


def _check_name(name) -> str:
    if not isinstance(name, str) or not _C_IDENTIFIER.match(name) or name in _C_KEYWORDS or name.startswith("__"):
        raise ValueError(f"export_c name must be a C identifier (ASCII letters, digits and _, not starting with a "
                         f"digit or '__', not a C keyword), got {name!r}")
    return name


def _simulator(sim_or_diagram):
    from .diagram import Diagram
    from .runtime import Simulator

    if isinstance(sim_or_diagram, Simulator):
        return sim_or_diagram
    if isinstance(sim_or_diagram, Diagram):
        return sim_or_diagram.compile(log=None, progress=False)
    raise ValueError(f"export_c needs a Diagram or a compiled Simulator (diagram.compile()), "
                     f"got {type(sim_or_diagram).__name__}")


# -- the loop's LLVM module --------------------------------------------------------------


def _loop_signature():
    from numba import types

    f64, i64, i32 = types.float64, types.int64, types.int32
    vec = lambda t: types.Array(t, 1, "C")  # noqa: E731
    return (i64, i64, types.Array(i32, 2, "C"), vec(i64), vec(f64), vec(f64), vec(f64), vec(f64), vec(i64),
            vec(i64), types.Array(f64, 2, "C"), i64, vec(i64))


def _linkable_module(library):
    """A private copy of a finalized numba code library's module, as numba links it into other code."""
    import llvmlite.binding as ll

    try:
        module = library._get_module_for_linking()
    except (AttributeError, RuntimeError) as exc:  # numba's internal API; named here so a change shows clearly
        raise DiagramError(f"export_c: cannot read the compiled loop's LLVM module from numba ({exc})") from exc
    return ll.parse_bitcode(module.as_bitcode())


def _loop_module(sim):
    import numba

    if numba.config.DISABLE_JIT:
        raise DiagramError("export_c needs numba's compiler: NUMBA_DISABLE_JIT is set")
    loop = sim._loop
    sig = _loop_signature()
    if sig not in loop.overloads:
        loop.compile(sig)
    cres = loop.overloads[sig]
    return _linkable_module(cres.library), cres.fndesc.mangled_name


# -- what kernels use: exceptions they raise, symbols they need ---------------------------------------


class _Opaque:
    """A class or object in a pickled exception, by name only: nothing is imported or run."""

    qualname = "?"

    def __new__(cls, *args, **kwargs):
        return object.__new__(cls)

    def __init__(self, *args, **kwargs):
        pass

    def __setstate__(self, state):
        pass


class _NamesOnly(pickle.Unpickler):
    def find_class(self, module, name):
        return type(name, (_Opaque,), {"qualname": name, "__module__": module})


def _c_bytes(text: str) -> bytes:
    """The bytes of an LLVM ``c"..."`` string literal's body."""
    out = bytearray()
    i = 0
    while i < len(text):
        if text[i] == "\\":
            out.append(int(text[i + 1:i + 3], 16))
            i += 3
        else:
            out.append(ord(text[i]))
            i += 1
    return bytes(out)


_GLOBAL_BYTES = re.compile(r'=\s.*?constant \[\d+ x i8\] c"(.*)"', re.S)
_PICKLEDATA = re.compile(r"\.const\.pickledata\.[0-9a-f]+(\.\d+)?\Z")
_DEFINE = re.compile(r'define .*?@"?([^"(\s]+)"?\(')
_SYMBOL = re.compile(r'@"?([A-Za-z_][^"\s(),]*)"?')


def _exception_text(data: bytes) -> str:
    """``Class: args`` of a numba-pickled exception; an argument known only when raised shows as ``<value>``."""
    try:
        cls, args, _loc = _NamesOnly(io.BytesIO(data)).load()
    except Exception:  # noqa: BLE001 - anything numba pickled that we cannot read is shown as unknown
        return "an exception"
    name = getattr(cls, "qualname", type(cls).__name__)
    shown = [("<value>" if isinstance(a, _Opaque) else a.qualname if isinstance(a, type) and issubclass(a, _Opaque)
              else str(a)) for a in (args if isinstance(args, tuple) else (args,))]
    return f"{name}: {', '.join(shown)}" if shown else name


def _exception_key(data: bytes):
    """What identifies a raise site whatever compiled it: the class, the constant arguments, the function and line.

    Not the bytes: numba pickles the source file's absolute path, so a loop served from a cache written
    elsewhere (another checkout, another machine) carries other bytes for the same ``raise``.
    """
    try:
        cls, args, loc = _NamesOnly(io.BytesIO(data)).load()
    except Exception:  # noqa: BLE001 - unreadable: only identical bytes are the same site
        return data
    args = args if isinstance(args, tuple) else (args,)
    shown = tuple("<value>" if isinstance(a, _Opaque) else repr(a) for a in args)
    where = (loc[0], Path(str(loc[1])).name, loc[2]) if isinstance(loc, tuple) and len(loc) == 3 else None
    return (getattr(cls, "__module__", ""), getattr(cls, "qualname", type(cls).__name__), shown, where)


def _exceptions(module) -> dict[str, bytes]:
    """numba's pickled exceptions in ``module``: each ``.const.pickledata.*`` global's name, to its bytes.

    An exception's info struct (static, or built when a dynamic one is raised) points to one of them first.
    """
    found = {}
    for g in module.global_variables:
        if _PICKLEDATA.match(g.name) and not g.is_declaration:
            body = _GLOBAL_BYTES.search(str(g))
            if body:
                found[g.name] = _c_bytes(body.group(1))
    return found


def _undefined(module) -> set[str]:
    """Symbols ``module`` uses but does not define that are not libm's, libc's or LLVM intrinsics."""
    names = {f.name for f in module.functions if f.is_declaration and not f.name.startswith("llvm.")}
    names |= {g.name for g in module.global_variables if g.is_declaration}
    return names - _LIBM - _LIBC


def _users(module, symbols: set[str]) -> dict[str, set[str]]:
    """For each symbol, the functions of ``module`` whose bodies name it."""
    users: dict[str, set[str]] = {s: set() for s in symbols}
    current = None
    for line in str(module).splitlines():
        if line.startswith("define "):
            match = _DEFINE.match(line)
            current = match.group(1) if match else None
        elif line.startswith("}"):
            current = None
        elif current is not None and "@" in line:
            for name in _SYMBOL.findall(line):
                if name in users:
                    users[name].add(current)
    return users


def _keep_only(module, keep: set[str], machine) -> None:
    """Make every definition but ``keep`` local and drop what nothing kept reaches (no other change)."""
    import llvmlite.binding as ll

    for fn in module.functions:
        if not fn.is_declaration:
            fn.linkage = "external" if fn.name in keep else "internal"
    for g in module.global_variables:
        if not g.is_declaration:
            g.linkage = "internal"
    passes = ll.create_new_module_pass_manager()
    passes.add_global_dead_code_eliminate_pass()
    passes.add_strip_dead_prototype_pass()
    passes.run(module, ll.create_pass_builder(machine, ll.create_pipeline_tuning_options(speed_level=0)))


def _kernel_modules(kind, machine):
    """The LLVM modules of a kind's kernels compiled on their own, as the loop calls them, without wrappers."""
    from numba import types
    from numba.core.dispatcher import Dispatcher

    vec = types.Array(types.float64, 1, "C")
    modules = []
    for fn, n_arrays in ((kind.output, 4), (kind.update, 3)):
        if not isinstance(fn, Dispatcher):
            continue
        sig = (types.int64,) + (vec,) * n_arrays
        if sig not in fn.overloads:
            try:
                fn.compile(sig)
            except Exception:  # noqa: BLE001 - e.g. a kernel given explicit signatures: then it is not attributed
                continue
        cres = fn.overloads[sig]
        module = _linkable_module(cres.library)
        _keep_only(module, {cres.fndesc.mangled_name}, machine)
        modules.append(module)
    return modules


@dataclass
class _KindUse:
    exceptions: set  # of _exception_key
    undefined: set[str]


def _kind_uses(layout, machine) -> list[_KindUse]:
    uses = []
    for kind in layout.kinds:
        exceptions, undefined = set(), set()
        for module in _kernel_modules(kind, machine):
            exceptions |= {_exception_key(data) for data in _exceptions(module).values()}
            undefined |= _undefined(module)
        uses.append(_KindUse(exceptions, undefined))
    return uses


def _blocks_of(layout, kinds: set[int]) -> list[str]:
    return [f"{fb.name!r} ({type(fb.block).__name__})" for fb in layout.blocks if fb.kind in kinds]


def _what(symbol: str) -> str:
    if symbol.startswith(("numba_ez_", "numba_xx")):
        return "np.linalg: LAPACK or BLAS from SciPy through numba's helper library"
    if "rnd" in symbol or "random" in symbol:
        return "np.random or random: numba's generator state, kept by its helper library"
    if symbol.startswith("numba_gil") or symbol.startswith(("PyObject", "PySys")):
        return "Python objects, e.g. print()"
    if symbol.startswith("NRT_"):
        return "numba's runtime beyond plain array allocation (lists, dicts, growing or copied containers)"
    if symbol.startswith("numba_"):
        return "numba's helper library, which lives in its Python extension"
    if symbol.startswith(("Py", "_Py")):
        return "the Python C API"
    return "a function outside libc and libm"


def _refuse(layout, uses: list[_KindUse], foreign: set[str]) -> None:
    lines = []
    for symbol in sorted(foreign):
        kinds = {i for i, use in enumerate(uses) if symbol in use.undefined}
        where = ", ".join(_blocks_of(layout, kinds)) or "the generated loop"
        lines.append(f"{symbol} ({_what(symbol)}) used by {where}")
    raise DiagramError("export_c: this diagram cannot run without Python: " + "; ".join(lines)
                       + ". Replace those blocks, or keep their kernels to fixed-size loops over x, u, p and y")


# -- LLVM IR of the C interface --------------------------------------------------------------------


def _ir_string(data: bytes) -> str:
    body = "".join(chr(b) if 32 <= b < 127 and b not in (34, 92) else f"\\{b:02X}" for b in data)
    return f'[{len(data)} x i8] c"{body}"'


def _ir_cstring(text: str) -> str:
    return _ir_string(text.encode() + bytes(1))


def _ir_doubles(values) -> str:
    import numpy as np

    values = np.ascontiguousarray(values, dtype=np.float64)
    if values.size == 0:
        return "[0 x double] zeroinitializer"
    items = ", ".join(f"double 0x{struct.unpack('<Q', struct.pack('<d', v))[0]:016X}" for v in values.tolist())
    return f"[{values.size} x double] [{items}]"


def _ir_ints(values, bits: int) -> str:
    import numpy as np

    values = [int(v) for v in np.ravel(values)]
    if not values:
        return f"[0 x i{bits}] zeroinitializer"
    return f"[{len(values)} x i{bits}] [{', '.join(f'i{bits} {v}' for v in values)}]"


def _array_args(pointer: str, shape: tuple[int, ...], itemsize: int) -> list[tuple[str, str]]:
    """numba's flattened array argument: meminfo, parent, nitems, itemsize, data, shape, strides (C order)."""
    strides, step = [], itemsize
    for n in reversed(shape):
        strides.insert(0, step)
        step *= n
    return ([("ptr", "null"), ("ptr", "null"), ("i64", str(math.prod(shape))), ("i64", str(itemsize)),
             ("ptr", pointer)] + [("i64", str(n)) for n in shape] + [("i64", str(s)) for s in strides])


class _Glue:
    """The C interface of one exported loop, as LLVM IR text (opaque pointers)."""

    def __init__(self, name: str, sim, run_name: str, exceptions: dict[str, str], params: list[CParam],
                 inputs: list[tuple[int, int, int]], outputs: list[tuple[int, int, int]]):
        self.name, self.sim, self.run_name = name, sim, run_name
        lay = sim.layout
        self.nx, self.np, self.ns, self.nu = lay.x0.size, sim.P.size, lay.n_signals, lay.n_gather_scratch
        self.x_at = _ARRAYS
        self.p_at = self.x_at + 8 * self.nx
        self.s_at = self.p_at + 8 * self.np
        self.u_at = self.s_at + 8 * self.ns
        self.size = self.u_at + 8 * self.nu
        self.exceptions, self.params, self.inputs, self.outputs = exceptions, params, inputs, outputs
        self.lines: list[str] = []
        self.n_tmp = 0

    def tmp(self) -> str:
        self.n_tmp += 1
        return f"%t{self.n_tmp}"

    def g(self, what: str) -> str:
        return f"@{self.name}__{what}"

    def emit(self, *lines: str) -> None:
        self.lines.extend(lines)

    def field(self, base: str, offset: int) -> str:
        t = self.tmp()
        self.emit(f"  {t} = getelementptr inbounds i8, ptr {base}, i64 {offset}")
        return t

    def copy(self, dst: str, src: str, n_bytes: int) -> None:
        if n_bytes:
            self.emit(f"  call void @llvm.memcpy.p0.p0.i64(ptr {dst}, ptr {src}, i64 {n_bytes}, i1 false)")

    def source(self) -> str:
        self.constants()
        self.declarations()
        self.new_reset_free()
        self.step()
        self.set_param()
        return "\n".join(self.lines) + "\n"

    def constants(self) -> None:
        lay, g = self.sim.layout, self.g
        self.emit(f"{g('sched')} = private unnamed_addr constant {_ir_ints(lay.sched, 32)}, align 16",
                  f"{g('late')} = private unnamed_addr constant {_ir_ints(lay.late, 64)}, align 16",
                  f"{g('gather')} = private unnamed_addr constant {_ir_ints(lay.gather_index, 64)}, align 16",
                  f"{g('x0')} = private unnamed_addr constant {_ir_doubles(lay.x0)}, align 16",
                  f"{g('p0')} = private unnamed_addr constant {_ir_doubles(self.sim.P)}, align 16",
                  f"{g('empty')} = private unnamed_addr constant [2 x i64] zeroinitializer, align 16")
        strings = {
            "fmt_error": f"tick %lld: %s (the state may be part-way through that tick: call {self.name}_reset)",
            "fmt_stop": "tick %lld: block '%s' asked to stop",
            "unknown": "a kernel raised an exception numba did not describe",
            "no_state": "no state (NULL)",
        }
        for key, text in strings.items():
            self.emit(f"{g(key)} = private unnamed_addr constant {_ir_cstring(text)}")
        for i, fb in enumerate(lay.blocks):
            self.emit(f"{g(f'block{i}')} = private unnamed_addr constant {_ir_cstring(fb.name)}")
        names = ", ".join(f"ptr {g(f'block{i}')}" for i in range(len(lay.blocks)))
        self.emit(f"{g('blocks')} = private unnamed_addr constant [{len(lay.blocks)} x ptr] [{names}]")
        for i, text in enumerate(self.exceptions.values()):
            self.emit(f"{g(f'exc{i}')} = private unnamed_addr constant {_ir_cstring(text)}")
        for i, p in enumerate(self.params):
            self.emit(f"{g(f'param{i}')} = private unnamed_addr constant {_ir_cstring(p.name)}")

    def declarations(self) -> None:
        self.emit("declare ptr @malloc(i64)", "declare void @free(ptr)", "declare i32 @strcmp(ptr, ptr)",
                  "declare i32 @snprintf(ptr, i64, ptr, ...)",
                  "declare void @llvm.memcpy.p0.p0.i64(ptr, ptr, i64, i1)",
                  "declare void @llvm.memset.p0.i64(ptr, i8, i64, i1)")
        for name in self.exceptions:
            self.emit(f"@\"{name}\" = external constant i8")

    def new_reset_free(self) -> None:
        n, g = self.name, self.g
        self.emit(f"define ptr @{n}_new() {{", "entry:", f"  %s = call ptr @malloc(i64 {self.size})",
                  "  %none = icmp eq ptr %s, null", "  br i1 %none, label %fail, label %ok", "ok:")
        self.copy(self.field("%s", self.p_at), g("p0"), 8 * self.np)
        self.emit(f"  call void @{n}_reset(ptr %s)", "  ret ptr %s", "fail:", "  ret ptr null", "}")

        self.emit(f"define void @{n}_reset(ptr %s) {{", "entry:", "  store i64 0, ptr %s")
        self.emit(f"  store i64 0, ptr {self.field('%s', _FAILED)}")
        for j, v in enumerate((0, 0, -1, 0)):
            self.emit(f"  store i64 {v}, ptr {self.field('%s', _STATUS + 8 * j)}")
        self.emit(f"  store i8 0, ptr {self.field('%s', _MESSAGE)}")
        self.copy(self.field("%s", self.x_at), g("x0"), 8 * self.nx)
        for at, count in ((self.s_at, self.ns), (self.u_at, self.nu)):
            if count:
                self.emit(f"  call void @llvm.memset.p0.i64(ptr {self.field('%s', at)}, i8 0, i64 {8 * count}, "
                          "i1 false)")
        self.emit("  ret void", "}")

        self.emit(f"define void @{n}_free(ptr %s) {{", "  call void @free(ptr %s)", "  ret void", "}")
        self.emit(f"define ptr @{n}_last_error(ptr %s) {{", "entry:", "  %none = icmp eq ptr %s, null",
                  "  br i1 %none, label %null, label %ok", "null:", f"  ret ptr {g('no_state')}", "ok:",
                  f"  %m = getelementptr inbounds i8, ptr %s, i64 {_MESSAGE}", "  ret ptr %m", "}")

    def run_call(self) -> tuple[str, str]:
        """The declaration of the loop function and its call for one tick at ``%k``."""
        lay, g = self.sim.layout, self.g
        args = [("ptr", "%retptr"), ("ptr", "%excinfo"), ("i64", "%k"), ("i64", "1")]
        args += _array_args(g("sched"), lay.sched.shape, 4)
        args += _array_args(g("late"), lay.late.shape, 8)
        for at, count in ((self.x_at, self.nx), (self.p_at, self.np), (self.s_at, self.ns), (self.u_at, self.nu)):
            args += _array_args(self.field("%s", at), (count,), 8)
        args += _array_args(g("gather"), lay.gather_index.shape, 8)
        args += _array_args(g("empty"), (0,), 8)
        args += _array_args(g("empty"), (0, 0), 8)
        args += [("i64", "1")]
        args += _array_args(self.field("%s", _STATUS), (4,), 8)
        declaration = f"declare i32 @\"{self.run_name}\"({', '.join(t for t, _ in args)})"
        call = f"  %rc = call i32 @\"{self.run_name}\"({', '.join(f'{t} {v}' for t, v in args)})"
        return declaration, call

    def step(self) -> None:
        n, g = self.name, self.g
        self.emit(f"define i32 @{n}_step(ptr %s, ptr %in, ptr %out) {{", "entry:",
                  "  %retptr = alloca [4 x i64], align 8", "  %excinfo = alloca ptr, align 8",
                  f"  %failedp = getelementptr inbounds i8, ptr %s, i64 {_FAILED}",
                  "  %failed = load i64, ptr %failedp", "  %refuse = icmp ne i64 %failed, 0",
                  "  br i1 %refuse, label %refused, label %go", "refused:", "  ret i32 -2", "go:",
                  "  store ptr null, ptr %excinfo")
        for p_offset, in_offset, width in self.inputs:
            src = self.tmp()
            self.emit(f"  {src} = getelementptr inbounds double, ptr %in, i64 {in_offset}")
            self.copy(self.field("%s", self.p_at + 8 * p_offset), src, 8 * width)
        self.emit("  %k = load i64, ptr %s", f"  %st0 = getelementptr inbounds i8, ptr %s, i64 {_STATUS}",
                  "  store i64 %k, ptr %st0", f"  %st2 = getelementptr inbounds i8, ptr %s, i64 {_STATUS + 16}",
                  "  store i64 -1, ptr %st2")
        declaration, call = self.run_call()
        self.emit(call, "  %bad = icmp ne i32 %rc, 0", "  br i1 %bad, label %error, label %ran", "error:",
                  "  store i64 1, ptr %failedp", "  %e = load ptr, ptr %excinfo",
                  "  %noinfo = icmp eq ptr %e, null", "  br i1 %noinfo, label %report, label %described",
                  "described:", "  %pickled = load ptr, ptr %e")
        text = g("unknown")
        for i, exc in enumerate(self.exceptions):
            same, chosen = self.tmp(), self.tmp()
            self.emit(f"  {same} = icmp eq ptr %pickled, @\"{exc}\"",
                      f"  {chosen} = select i1 {same}, ptr {g(f'exc{i}')}, ptr {text}")
            text = chosen
        # a dynamic exception's info and its arguments were malloc'd when it was raised (NRT_Allocate)
        self.emit("  %unwrapp = getelementptr inbounds i8, ptr %e, i64 24", "  %unwrap = load ptr, ptr %unwrapp",
                  "  %dynamic = icmp ne ptr %unwrap, null", "  br i1 %dynamic, label %release, label %report",
                  "release:", "  %argsp = getelementptr inbounds i8, ptr %e, i64 16", "  %args = load ptr, ptr %argsp",
                  "  call void @free(ptr %args)", "  call void @free(ptr %e)", "  br label %report", "report:",
                  f"  %text = phi ptr [ {g('unknown')}, %error ], [ {text}, %described ], [ {text}, %release ]")
        text = "%text"
        self.emit(f"  %msg = getelementptr inbounds i8, ptr %s, i64 {_MESSAGE}",
                  f"  call i32 (ptr, i64, ptr, ...) @snprintf(ptr %msg, i64 {MESSAGE_BYTES}, ptr {g('fmt_error')}, "
                  f"i64 %k, ptr {text})", "  ret i32 -1", "ran:", "  %k1 = add i64 %k, 1", "  store i64 %k1, ptr %s")
        for s_offset, out_offset, width in self.outputs:
            dst = self.tmp()
            self.emit(f"  {dst} = getelementptr inbounds double, ptr %out, i64 {out_offset}")
            self.copy(dst, self.field("%s", self.s_at + 8 * s_offset), 8 * width)
        n_blocks = len(self.sim.layout.blocks)
        self.emit("  %stop = load i64, ptr %st2", "  %stopped = icmp sge i64 %stop, 0",
                  "  br i1 %stopped, label %stopping, label %done", "stopping:", "  store i64 -1, ptr %st2",
                  f"  %namep = getelementptr inbounds [{n_blocks} x ptr], ptr {g('blocks')}, i64 0, i64 %stop",
                  "  %blockname = load ptr, ptr %namep",
                  f"  %msg2 = getelementptr inbounds i8, ptr %s, i64 {_MESSAGE}",
                  f"  call i32 (ptr, i64, ptr, ...) @snprintf(ptr %msg2, i64 {MESSAGE_BYTES}, ptr {g('fmt_stop')}, "
                  "i64 %k, ptr %blockname)", "  ret i32 1", "done:", "  ret i32 0", "}", declaration)

    def set_param(self) -> None:
        n = self.name
        self.emit(f"define internal i32 @{n}__check(ptr %v, i32 %n, i1 %finite) {{", "entry:",
                  "  %empty = icmp sle i32 %n, 0", "  br i1 %empty, label %ok, label %loop", "loop:",
                  "  %i = phi i32 [ 0, %entry ], [ %i1, %next ]",
                  "  %p = getelementptr inbounds double, ptr %v, i32 %i", "  %x = load double, ptr %p",
                  "  %nan = fcmp uno double %x, %x", "  br i1 %nan, label %bad, label %inf", "inf:",
                  "  %ax = call double @llvm.fabs.f64(double %x)",
                  "  %isinf = fcmp oeq double %ax, 0x7FF0000000000000", "  %badinf = and i1 %isinf, %finite",
                  "  br i1 %badinf, label %bad, label %next", "next:", "  %i1 = add i32 %i, 1",
                  "  %more = icmp slt i32 %i1, %n", "  br i1 %more, label %loop, label %ok", "ok:", "  ret i32 0",
                  "bad:", "  ret i32 -3", "}", "declare double @llvm.fabs.f64(double)")
        self.emit(f"define i32 @{n}_set_param(ptr %s, ptr %name, ptr %values, i32 %n) {{", "entry:",
                  "  %noname = icmp eq ptr %name, null", "  br i1 %noname, label %unknown, label %try0")
        for i, p in enumerate(self.params):
            self.emit(f"try{i}:", f"  %c{i} = call i32 @strcmp(ptr %name, ptr {self.g(f'param{i}')})",
                      f"  %hit{i} = icmp eq i32 %c{i}, 0", f"  br i1 %hit{i}, label %found{i}, label %try{i + 1}",
                      f"found{i}:")
            if not p.settable:
                self.emit("  ret i32 -2")
                continue
            self.emit(f"  %w{i} = icmp ne i32 %n, {p.width}", f"  %nv{i} = icmp eq ptr %values, null",
                      f"  %nvw{i} = and i1 %nv{i}, {'true' if p.width else 'false'}",
                      f"  %reject{i} = or i1 %w{i}, %nvw{i}",
                      f"  br i1 %reject{i}, label %unknown, label %check{i}", f"check{i}:",
                      f"  %r{i} = call i32 @{n}__check(ptr %values, i32 %n, i1 {'true' if p.finite else 'false'})",
                      f"  %valid{i} = icmp eq i32 %r{i}, 0", f"  br i1 %valid{i}, label %write{i}, label %refused",
                      f"write{i}:")
            self.copy(self.field("%s", self.p_at + 8 * p.offset), "%values", 8 * p.width)
            self.emit("  ret i32 0")
        self.emit(f"try{len(self.params)}:", "  br label %unknown", "unknown:", "  ret i32 -1", "refused:",
                  "  ret i32 -3", "}")


# -- what the header says ------------------------------------------------------------------------


def _default_packing():
    from palpate.blocks.base import Block

    return Block.pack_params


def _params(sim) -> list[CParam]:
    params = []
    for fb in sim.layout.blocks:
        identity = type(fb.block).pack_params is _default_packing()
        offset = fb.p.start
        for name, value in sim._values[fb.name].items():
            params.append(CParam(f"{fb.name}.{name}", offset if identity else fb.p.start, int(value.size), identity,
                                 name in fb.block.finite_params, 0 if identity else fb.p.stop - fb.p.start))
            offset += int(value.size)
        if identity and offset != fb.p.stop:
            raise DiagramError(f"export_c: block {fb.name!r} packs {fb.p.stop - fb.p.start} parameter values but "
                               f"declares {offset - fb.p.start}")
    return params


def _ports(sim) -> tuple[list[CPort], list[CPort], list, list]:
    lay = sim.layout
    inputs, outputs, copy_in, copy_out = [], [], [], []
    at = 0
    for name in lay.exported_inputs:
        fb = lay.by_name[name]
        width = fb.p.stop - fb.p.start
        inputs.append(CPort(name, at, width))
        copy_in.append((fb.p.start, at, width))
        at += width
    at = 0
    for name in lay.exported_outputs:
        sl = sim._signal(name)
        width = sl.stop - sl.start
        outputs.append(CPort(name, at, width))
        copy_out.append((sl.start, at, width))
        at += width
    return inputs, outputs, copy_in, copy_out


def _comment(text: str) -> str:
    return text.replace("*/", "* /")


def _stack_note(sim) -> list[str]:
    """A header line on the stack a specialized loop's working copies take (``codegen.generate_specialized_source``)."""
    from .codegen import STACK_PARAM_MAX

    if not getattr(sim, "_stacked", False):
        return []
    lay = sim.layout
    values = lay.x0.size + lay.n_signals + lay.n_gather_scratch + sum(
        fb.p.stop - fb.p.start for fb in lay.blocks if 0 < fb.p.stop - fb.p.start <= STACK_PARAM_MAX)
    return [f" * A step keeps working copies of the state and signals on the stack: about {8 * values} bytes",
            " *   (compiled with specialize=True)."]


def _header(export: CExport, sim, description: str) -> str:
    n, upper = export.name, export.name.upper()
    lay = sim.layout
    rows_in = [f" *   in[{p.offset}..{p.offset + p.width})  {_comment(p.name)}  (width {p.width})" for p in export.inputs]
    rows_out = [f" *   out[{p.offset}..{p.offset + p.width})  {_comment(p.name)}  (width {p.width})"
                for p in export.outputs]
    rows_par = [f" *   {_comment(p.name):<40} width {p.width:<5} " + (
        f"offset {p.offset:<6} settable{' (finite)' if p.finite else ''}" if p.settable else
        f"packed by Python with its block into P[{p.offset}..{p.offset + p.packed}): returns -2")
        for p in export.params]
    guard = f"{upper}_H"
    return "\n".join([
        f"/* {n}.h: {_comment(description)}, exported by palpate.diagrams.export.export_c.",
        f" * {len(lay.blocks)} blocks, base period {export.dt!r} s; compiled for {export.target} ({export.cpu}),",
        " * position-independent; link with the C math library: cc main.c " + f"{n}.o -lm",
        " *",
        f" * Inputs ({upper}_N_INPUTS doubles, in this order; {n}_step reads them all every tick):",
        *(rows_in or [" *   (none: pass NULL)"]),
        f" * Outputs ({upper}_N_OUTPUTS doubles, written by every successful or stopping step):",
        *(rows_out or [" *   (none: pass NULL)"]),
        f" * Parameters (\"block.param\" for {n}_set_param; width in doubles, offset into the packed parameter array P):",
        *(rows_par or [" *   (none)"]),
        " *",
        f" * {n}_step: 0 one tick done; 1 done, and a block asked to stop ({n}_last_error names it; stepping may",
        f" *   go on); -1 a kernel raised ({n}_last_error: the tick, the exception and its block); -2 refused",
        f" *   after an error until {n}_reset.",
        f" * {n}_set_param: 0 set; -1 unknown name, or n is not its width; -2 packed by Python (set it before",
        " *   export); -3 a value set_param refuses (NaN; an infinity where the parameter must be finite).",
        f" * {n}_reset: tick 0 and the initial state; parameters keep their values. One state per thread.",
        *_stack_note(sim),
        " */",
        f"#ifndef {guard}",
        f"#define {guard}",
        "",
        "#ifdef __cplusplus",
        'extern "C" {',
        "#endif",
        "",
        f"#define {upper}_N_INPUTS  {export.n_inputs}",
        f"#define {upper}_N_OUTPUTS {export.n_outputs}",
        f"#define {upper}_DT        {export.dt!r}",
        "",
        f"typedef struct {n}_state {n}_state;",
        "",
        f"{n}_state *{n}_new(void);",
        f"void {n}_reset({n}_state *s);",
        f"int {n}_step({n}_state *s, const double *in, double *out);",
        f"const char *{n}_last_error(const {n}_state *s);",
        f"void {n}_free({n}_state *s);",
        f"int {n}_set_param({n}_state *s, const char *param, const double *values, int n);",
        "",
        "#ifdef __cplusplus",
        "}",
        "#endif",
        "",
        f"#endif /* {guard} */",
        "",
    ])


# -- object code -----------------------------------------------------------------------------------


def _target_machine(target: str):
    import llvmlite.binding as ll
    from numba.core import config
    from numba.core.registry import cpu_target

    triple = ll.get_process_triple()
    if target == "generic":
        if not triple.startswith("x86_64"):
            raise ValueError(f"export_c target 'generic' means any x86-64 CPU; this machine is {triple}: "
                             "use target='host'")
        cpu, features = "x86-64", ""
    else:
        codegen = cpu_target.target_context.codegen()
        cpu, features = codegen._get_host_cpu_name(), codegen._tm_features
    machine = ll.Target.from_triple(triple).create_target_machine(
        cpu=cpu, features=features, opt=int(config.OPT), reloc="pic", codemodel="default")
    return machine, cpu


_DECLARE = re.compile(r'declare\s+(?P<head>.*?)@"?(?P<name>[^"(]+)"?\((?P<args>.*)\)')


def _signature(fn) -> tuple[str, list[str]]:
    """(return type, parameter types) of a declared function, from its IR text."""
    match = _DECLARE.search(str(fn))
    if match is None:
        return "", []
    return match.group("head").split()[-1], [a.split()[0] for a in match.group("args").split(",") if a.strip()]


_RUNTIME = {
    # numba's runtime as the loop calls it: allocation through malloc, NRT's MemInfo layout
    # {refct, dtor, dtor_info, data, size, external_allocator}; dtor(data, size, dtor_info)
    "NRT_Allocate": ("ptr", ["i64"], ["  %r = call ptr @malloc(i64 %a0)", "  ret ptr %r"]),
    "NRT_Free": ("void", ["ptr"], ["  call void @free(ptr %a0)", "  ret void"]),
    "NRT_MemInfo_alloc_safe_aligned": ("ptr", ["i64", "i32"], [
        "  %r = call ptr @NRT_MemInfo_alloc_aligned(i64 %a0, i32 %a1)", "  ret ptr %r"]),
    "NRT_MemInfo_alloc_aligned": ("ptr", ["i64", "i32"], [
        "  %wide = zext i32 %a1 to i64", "  %small = icmp ult i64 %wide, 8",
        "  %align = select i1 %small, i64 8, i64 %wide", "  %head = add i64 %a0, 48",
        "  %total = add i64 %head, %align", "  %mi = call ptr @malloc(i64 %total)",
        "  %none = icmp eq ptr %mi, null", "  br i1 %none, label %fail, label %ok", "ok:",
        "  %base = ptrtoint ptr %mi to i64", "  %first = add i64 %base, 48", "  %less = sub i64 %align, 1",
        "  %up = add i64 %first, %less", "  %mask = xor i64 %less, -1", "  %at = and i64 %up, %mask",
        "  %offset = sub i64 %at, %base", "  %data = getelementptr inbounds i8, ptr %mi, i64 %offset",
        "  store i64 1, ptr %mi", "  %f1 = getelementptr inbounds i8, ptr %mi, i64 8", "  store ptr null, ptr %f1",
        "  %f2 = getelementptr inbounds i8, ptr %mi, i64 16", "  store ptr null, ptr %f2",
        "  %f3 = getelementptr inbounds i8, ptr %mi, i64 24", "  store ptr %data, ptr %f3",
        "  %f4 = getelementptr inbounds i8, ptr %mi, i64 32", "  store i64 %a0, ptr %f4",
        "  %f5 = getelementptr inbounds i8, ptr %mi, i64 40", "  store ptr null, ptr %f5", "  ret ptr %mi",
        "fail:", "  ret ptr null"]),
    "NRT_MemInfo_call_dtor": ("void", ["ptr"], [
        "  %f1 = getelementptr inbounds i8, ptr %a0, i64 8", "  %dtor = load ptr, ptr %f1",
        "  %has = icmp ne ptr %dtor, null", "  br i1 %has, label %call, label %done", "call:",
        "  %f3 = getelementptr inbounds i8, ptr %a0, i64 24", "  %data = load ptr, ptr %f3",
        "  %f4 = getelementptr inbounds i8, ptr %a0, i64 32", "  %size = load i64, ptr %f4",
        "  %f2 = getelementptr inbounds i8, ptr %a0, i64 16", "  %info = load ptr, ptr %f2",
        "  call void %dtor(ptr %data, i64 %size, ptr %info)", "  br label %done", "done:",
        "  call void @free(ptr %a0)", "  ret void"]),
}
"""The numba runtime functions the object defines (locally), by what they must be declared as."""


def _definition(name: str, ret: str, args: list[str], body: list[str]) -> str:
    params = ", ".join("..." if t == "..." else f"{t} %a{i}" for i, t in enumerate(args))
    return "\n".join([f'define {ret} @"{name}"({params}) {{', "entry:", *body, "}"])


def _runtime_stubs(module) -> str:
    """Definitions of the numba runtime functions ``module`` declares with the expected signature."""
    out = ["declare ptr @malloc(i64)", "declare void @free(ptr)"]
    for fn in module.functions:
        if fn.is_declaration and fn.name in _RUNTIME and _signature(fn) == _RUNTIME[fn.name][:2]:
            ret, args, body = _RUNTIME[fn.name]
            out.append(_definition(fn.name, ret, args, body))
            if fn.name == "NRT_MemInfo_alloc_safe_aligned" and "NRT_MemInfo_alloc_aligned" not in _declared(module):
                out.append(_definition("NRT_MemInfo_alloc_aligned", *_RUNTIME["NRT_MemInfo_alloc_aligned"]))
    return "\n".join(out) + "\n"


def _declared(module) -> set[str]:
    return {f.name for f in module.functions if f.is_declaration}


def _kept(dims, nd, m):
    """The axis of ``dims`` that is the ``m``-th one longer than 1."""
    seen = 0
    for i in range(nd):
        if dims[i] != 1:
            if seen == m:
                return i
            seen += 1
    return -1


def _attempt_nocopy_reshape(nd, dims, strides, newnd, newdims, newstrides, itemsize, is_f_order):
    """numba's ``numba_attempt_nocopy_reshape`` (numpy's ``_attempt_nocopy_reshape``), step for step.

    The strides of ``newdims`` over the same memory when no copy is needed (1), else 0; the
    length-1 axes of the old shape are skipped through :func:`_kept` instead of a copied list.
    """
    old_nd = 0
    n_old = 1
    for i in range(nd):
        if dims[i] != 1:
            old_nd += 1
            n_old *= dims[i]
    n_new = 1
    for i in range(newnd):
        n_new *= newdims[i]
    if n_new != n_old:
        return 0
    if n_new == 0:
        for i in range(newnd):
            newstrides[i] = itemsize
        return 1
    oi, oj, ni, nj = 0, 1, 0, 1
    while ni < newnd and oi < old_nd:
        n_new = newdims[ni]
        n_old = dims[_kept(dims, nd, oi)]
        while n_new != n_old:
            if n_new < n_old:
                n_new *= newdims[nj]
                nj += 1
            else:
                n_old *= dims[_kept(dims, nd, oj)]
                oj += 1
        for ok in range(oi, oj - 1):
            a, b = _kept(dims, nd, ok), _kept(dims, nd, ok + 1)
            if is_f_order:
                if strides[b] != dims[a] * strides[a]:
                    return 0
            elif strides[a] != dims[b] * strides[b]:
                return 0
        if is_f_order:
            newstrides[ni] = strides[_kept(dims, nd, oi)]
            for nk in range(ni + 1, nj):
                newstrides[nk] = newstrides[nk - 1] * newdims[nk - 1]
        else:
            newstrides[nj - 1] = strides[_kept(dims, nd, oj - 1)]
            for nk in range(nj - 1, ni, -1):
                newstrides[nk - 1] = newstrides[nk] * newdims[nk]
        ni = nj
        nj += 1
        oi = oj
        oj += 1
    last = newstrides[ni - 1] if ni >= 1 else itemsize
    if is_f_order:
        last *= newdims[ni - 1]
    for nk in range(ni, newnd):
        newstrides[nk] = last
    return 1


_compiled_helpers: dict[str, tuple] = {}


def _reshape_helper():
    """(LLVM module, mangled name) of :func:`_attempt_nocopy_reshape` compiled by numba (once per process)."""
    if "reshape" not in _compiled_helpers:
        from numba import njit, types

        intp_p = types.CPointer(types.intp)
        kept = njit(types.intp(intp_p, types.intp, types.intp), cache=True, nogil=True)(_kept)
        globals_ = dict(_attempt_nocopy_reshape.__globals__, _kept=kept)
        py = type(_attempt_nocopy_reshape)(_attempt_nocopy_reshape.__code__, globals_, "_attempt_nocopy_reshape")
        py.__module__ = __name__
        sig = types.int32(types.intp, intp_p, intp_p, types.intp, intp_p, intp_p, types.intp, types.int32)
        fn = njit(sig, nogil=True)(py)
        cres = fn.overloads[sig.args]
        _compiled_helpers["reshape"] = (cres.library, cres.fndesc.mangled_name)
    library, mangled = _compiled_helpers["reshape"]
    return _linkable_module(library), mangled


_HELPERS = {
    # numba's helper library, C functions with no Python in them, as the loop declares them
    "numba_attempt_nocopy_reshape": ("i32", ["i64", "ptr", "ptr", "i64", "ptr", "ptr", "i64", "i32"], _reshape_helper),
}


def _link_helpers(module) -> None:
    """Define the helper-library functions ``module`` declares (:data:`_HELPERS`) by numba-compiled ports."""
    for fn in list(module.functions):
        if not (fn.is_declaration and fn.name in _HELPERS and _signature(fn) == _HELPERS[fn.name][:2]):
            continue
        ret, args, build = _HELPERS[fn.name]
        helper, mangled = build()
        helper_fn = helper.get_function(mangled)
        helper_fn.linkage = "external"
        params = ", ".join(f"{t} %a{i}" for i, t in enumerate(args))
        module.link_in(helper)
        _link_in(module, "\n".join([
            f'declare i32 @"{mangled}"(ptr, ptr, {", ".join(args)})',
            f'define {ret} @"{fn.name}"({params}) {{', "entry:", f"  %ret = alloca {ret}", "  %exc = alloca ptr",
            f'  %rc = call i32 @"{mangled}"(ptr %ret, ptr %exc, {params})', f"  %v = load {ret}, ptr %ret",
            f"  ret {ret} %v", "}"]) + "\n")


_UNWRAP = "__excinfo_unwrap_args"
"""numba's function that boxes a dynamic exception's arguments as Python objects; only Python calls it."""


def _python_stubs(module, symbols: set[str]) -> str:
    """Definitions that abort, for Python C API symbols only numba's exception boxing (never called here) names."""
    out = ["declare void @abort()"]
    for fn in module.functions:
        if fn.is_declaration and fn.name in symbols:
            ret, args = _signature(fn)
            out.append(_definition(fn.name, ret, args, ["  call void @abort()", "  unreachable"]))
    for g in module.global_variables:
        if g.is_declaration and g.name in symbols:
            kind = str(g).rsplit("global", 1)[-1].strip() or "i8"
            out.append(f'@"{g.name}" = global {kind} zeroinitializer')
    return "\n".join(out) + "\n"


def _link_in(module, text: str) -> None:
    import llvmlite.binding as ll

    other = ll.parse_assembly(text)
    other.triple, other.data_layout = module.triple, module.data_layout
    module.link_in(other)


def _link(loop_module, run_name: str, glue_text: str, api: list[str], machine) -> set[str]:
    """Link the glue and the runtime stubs into the loop's module, keep only the API; return what stays undefined."""
    if run_name not in {f.name for f in loop_module.functions}:
        raise DiagramError(f"export_c: the compiled loop {run_name} is not in its own LLVM module")
    for g in loop_module.global_variables:
        if _PICKLEDATA.match(g.name) and not g.is_declaration:
            g.linkage = "external"
    _link_in(loop_module, _runtime_stubs(loop_module))
    _link_helpers(loop_module)
    _link_in(loop_module, glue_text)
    keep = set(api)
    _keep_only(loop_module, keep, machine)
    python = {s for s in _undefined(loop_module) if s.startswith(("Py", "_Py"))}
    users = _users(loop_module, python)
    boxing_only = {s for s in python if users[s] and all(u.startswith(_UNWRAP) for u in users[s])}
    if boxing_only:
        _link_in(loop_module, _python_stubs(loop_module, boxing_only))
        _keep_only(loop_module, keep, machine)
    loop_module.verify()
    return _undefined(loop_module)


def export_c(sim_or_diagram, directory, name: str = "loop", target: str = "host") -> CExport:
    """Write ``<directory>/<name>.o`` and ``<name>.h``: the compiled diagram as a C library (see the module doc).

    sim_or_diagram: a compiled :class:`~palpate.diagrams.runtime.Simulator` (its loop, its
        parameters as they are now) or a :class:`~palpate.diagrams.Diagram` (compiled here).
    name: the C prefix of every symbol (``name_new``, ``NAME_N_INPUTS``); a C identifier.
    target: ``"host"`` (this CPU) or ``"generic"`` (any x86-64).

    Build a program with ``cc main.c name.o -lm``. Raises :class:`~palpate.diagrams.DiagramError`
    naming the blocks whose kernels need Python or numba's runtime.
    """
    name = _check_name(name)
    from palpate.blocks.checks import one_of

    target = one_of("export_c target", target, TARGETS)
    sim = _simulator(sim_or_diagram)
    machine, cpu = _target_machine(target)
    module, run_name = _loop_module(sim)
    layout = sim.layout
    uses = _kind_uses(layout, machine)
    if any(g.name.startswith("numba.dynamic.globals") for g in module.global_variables):
        raise DiagramError("export_c: a kernel holds an address of this Python process (a ctypes or cffi function "
                           "pointer); it cannot run elsewhere: " + ", ".join(
                               _blocks_of(layout, {i for i in range(len(uses))})))
    exceptions = {}
    for glob, data in _exceptions(module).items():
        key = _exception_key(data)
        kinds = {i for i, use in enumerate(uses) if key in use.exceptions}
        blocks = _blocks_of(layout, kinds)
        where = (f"in block {blocks[0]}" if len(blocks) == 1 else
                 f"in one of the blocks {', '.join(blocks)}" if blocks else "in the generated loop")
        exceptions[glob] = f"{_exception_text(data)}, {where}"
    params = _params(sim)
    inputs, outputs, copy_in, copy_out = _ports(sim)
    glue = _Glue(name, sim, run_name, exceptions, params, copy_in, copy_out)
    api = [f"{name}_{f}" for f in ("new", "reset", "step", "last_error", "free", "set_param")]
    undefined = _link(module, run_name, glue.source(), api, machine)
    if undefined:
        _refuse(layout, uses, undefined)
    obj = machine.emit_object(module)
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    export = CExport(name, directory / f"{name}.o", directory / f"{name}.h", target, cpu, float(layout.dt),
                     tuple(inputs), tuple(outputs), tuple(params))
    description = f"a palpate diagram of {len(layout.kinds)} block kinds" + (
        ", specialized loop" if sim.specialized else ", table loop")
    write_atomically(export.object_path, lambda fh: fh.write(obj))
    write_text_atomically(export.header_path, _header(export, sim, description))
    return export


# -- the command line: palpate export FILE_OR_MODULE:FUNCTION -o DIR -----------------------------------------


def load_source(spec: str):
    """The Diagram (or Simulator) that ``spec`` names: a saved diagram ``FILE.toml``/``FILE.json``
    (:meth:`Diagram.load`), or ``MODULE:FUNCTION`` / ``path/to/file.py:FUNCTION`` called with no arguments.

    Raises ValueError naming what could not be found or what the function returned.
    """
    import importlib
    import importlib.util
    import sys

    from .diagram import Diagram
    from .runtime import Simulator

    where, colon, function = str(spec).rpartition(":")
    if not colon or not function.isidentifier():
        path = Path(spec)
        if path.suffix.lower() not in (".toml", ".json"):
            raise ValueError(f"export source must be FILE.toml, FILE.json or MODULE:FUNCTION, got {spec!r}")
        if not path.is_file():
            raise ValueError(f"export source {spec!r}: no such file")
        return Diagram.load(path)
    if where.endswith(".py") or "/" in where or "\\" in where:
        path = Path(where)
        if not path.is_file():
            raise ValueError(f"export source {spec!r}: no such file {where!r}")
        name = "palpate_export_" + re.sub(r"\W", "_", path.resolve().stem)
        module_spec = importlib.util.spec_from_file_location(name, path)
        module = importlib.util.module_from_spec(module_spec)
        sys.modules[name] = module  # numba's disk cache finds the kernels of a registered module
        module_spec.loader.exec_module(module)
    else:
        if "" not in sys.path and os.getcwd() not in sys.path:
            sys.path.insert(0, os.getcwd())  # as ``python -m`` does: modules of the current folder
        try:
            module = importlib.import_module(where)
        except ImportError as exc:
            raise ValueError(f"export source {spec!r}: cannot import {where!r} ({exc})") from exc
    make = getattr(module, function, None)
    if not callable(make):
        raise ValueError(f"export source {spec!r}: {where!r} has no function {function!r}")
    made = make()
    if not isinstance(made, (Diagram, Simulator)):
        raise ValueError(f"export source {spec!r}: {function}() must return a Diagram or a compiled Simulator, "
                         f"got {type(made).__name__}")
    return made


def command_options(p) -> None:
    """The options of ``palpate export``."""
    p.add_argument("source", metavar="FILE_OR_MODULE:FUNCTION",
                   help="a saved diagram (.toml or .json), or MODULE:FUNCTION or path/file.py:FUNCTION returning one")
    p.add_argument("-o", "--out", type=Path, required=True, metavar="DIR", help="where NAME.o and NAME.h go")
    p.add_argument("--name", default="loop", help="the C prefix of every symbol (default loop: loop_step, ...)")
    p.add_argument("--target", choices=TARGETS, default="host",
                   help="host: this CPU (default); generic: any x86-64 CPU")
    p.add_argument("--specialize", action="store_true",
                   help="compile the loop specialized to this diagram's layout (compile(specialize=True))")


def command(args) -> int:
    """Run ``palpate export``: exit 0, 2 for a source or name that does not work (one line on stderr)."""
    import sys

    from .diagram import Diagram

    try:
        _check_name(args.name)
        made = load_source(args.source)
    except ValueError as exc:
        print(f"palpate: error: {exc}", file=sys.stderr)
        return 2
    if isinstance(made, Diagram):
        made = made.compile(log=None, progress=False, specialize=args.specialize)
    export = export_c(made, args.out, name=args.name, target=args.target)
    print(f"wrote {export.object_path} and {export.header_path}: {export.n_inputs} inputs, "
          f"{export.n_outputs} outputs, dt {export.dt!r} s; build with: cc main.c {export.object_path} -lm")
    return 0
