"""The identity of compiled code, the fresh copies that carry it, and the folders that hold it.

Identity. A kind is the code that runs, so its key is a digest of everything
numba freezes into a kernel when the loop compiles it: the function's bytecode
and constants, its default arguments, its closure cells, the global values it
reads (numbers, strings, arrays, tuples, enum members; attributes of modules
and classes it names), the contents of the file it was defined in, and the
same, recursively, for every compiled or plain Python function it reaches
through globals, module attributes or cells. The generated loop's file name is
a hash of these digests, so a changed value anywhere gives a new loop in this
process (codegen's ``_loaded``) and in the next.

Fresh copies. Numba's own cache of a function is keyed by that function's
source file alone, and a dispatcher compiled once in a process keeps the
globals it saw then; so neither may serve a kernel or a helper whose values
changed in another module. The loop therefore never calls a user's dispatcher:
:func:`compiled_copy` gives every compiled function a kernel reaches (the
kernel itself, its helpers, an ODE's right-hand side, a ``Function`` block's
function, their callees) as a copy whose globals and cells point at the
copies of its callees, compiled once per identity in a process and cached on
disk under ``<cache>/kernels`` keyed by that identity (:class:`IdentityCache`).

A function whose module is not registered in sys.modules (a file loaded with
importlib.util.spec_from_file_location and never registered, code exec'd in a
fresh namespace) cannot be rebuilt from a disk cache in another process: it
and the loop holding it are compiled without one.

Functions of installed libraries (numpy, numba, the standard library; not
palpate) are named, not hashed and not copied: they change only with a
reinstall. A value with no stable description (its repr shows a memory
address) is identified by the object itself: it is pinned, so its id is never
reused, and the loop holding it is compiled once per process.

Folders. ``<cache>`` is ``$PALPATE_CACHE_DIR``, else ``~/.cache/palpate``
(:func:`cache_dir`); a broken entry (truncated, garbage, unreadable) or one that
cannot be written (a full disk) gives a one-line :class:`CacheWarning` and the
code is compiled again, never a traceback.
"""

from __future__ import annotations

import enum
import hashlib
import inspect
import os
import pickle
import re
import shutil
import sys
import sysconfig
import tempfile
import types
import warnings
from pathlib import Path

import numba
import numpy as np
from numba.core.caching import CompileResultCacheImpl, FunctionCache, IndexDataCacheFile, NullCache
from numba.core.dispatcher import Dispatcher

from palpate.blocks import symbol_names

from .errors import CacheWarning

__all__ = ["CacheWarning", "cache_dir", "compiled_copy", "kernel_fingerprint", "kernel_cachable", "Fingerprint",
           "IdentityCache", "GuardedCache"]

# -- folders ----------------------------------------------------------------------------

_warned: set[str] = set()


def warn_once(message: str) -> None:
    """A :class:`CacheWarning` with ``message``, once per process."""
    if message not in _warned:
        _warned.add(message)
        warnings.warn(message, CacheWarning, stacklevel=3)


def _unwritable(root: Path) -> str | None:
    """Why compiled code cannot be written under ``root`` (None if it can)."""
    try:
        (root / "loops").mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=root / "loops", prefix=".write-test-"):
            pass
    except OSError as exc:
        return exc.strerror or str(exc)
    return None


def cache_dir() -> Path:
    """Where generated loops and their compiled code live: ``$PALPATE_CACHE_DIR``, else ``~/.cache/palpate``.

    A location that cannot be written (read-only, or a file) gives a one-line
    :class:`CacheWarning` and a per-user folder under the system's temporary directory instead.
    """
    root = Path(os.environ.get("PALPATE_CACHE_DIR") or os.path.join(os.path.expanduser("~"), ".cache", "palpate"))
    reason = _unwritable(root)
    if reason is None:
        return root
    fallback = Path(tempfile.gettempdir()) / f"palpate-cache-{os.getuid() if hasattr(os, 'getuid') else 'user'}"
    if _unwritable(fallback) is not None:
        fallback = Path(tempfile.mkdtemp(prefix="palpate-cache-"))
    warn_once(f"palpate: the compiled-code cache {root} cannot be written ({reason}); using {fallback} "
              "instead (set PALPATE_CACHE_DIR to choose another)")
    return fallback


def write_source(path: Path, text: str) -> bool:
    """``text`` in the file ``path`` (written atomically unless it holds it already); False if it cannot be.

    An entry that is not a readable text file of its own (a folder, bytes that are not
    UTF-8, a truncated write) is replaced; one that cannot be written (a full disk,
    a read-only folder) gives a :class:`CacheWarning` and False.
    """
    data = text.encode()
    try:
        if path.is_dir() and not path.is_symlink():
            warn_once(f"palpate: the compiled-code cache entry {path} is a folder; replacing it")
            shutil.rmtree(path)
        elif path.is_file() and path.read_bytes() == data:
            return True
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".tmp-", suffix=".py")
        try:
            with os.fdopen(fd, "wb") as fh:
                fh.write(data)
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
    except OSError as exc:
        warn_once(f"palpate: cannot write the generated loop {path} ({exc.strerror or exc}); compiling it "
                  "without the disk cache")
        return False
    return True


def is_cache_error(exc: BaseException) -> bool:
    """Whether ``exc`` came from reading numba's on-disk cache (a truncated index, garbage data)."""
    tb = exc.__traceback__
    while tb is not None:
        if tb.tb_frame.f_code.co_filename.replace("\\", "/").endswith("numba/core/caching.py"):
            return True
        tb = tb.tb_next
    return isinstance(exc, (pickle.UnpicklingError, EOFError))


def drop_entries(folder: Path, stem: str, exc: BaseException) -> None:
    """Delete the numba index and data files ``folder/stem.*`` (a broken entry), with a warning."""
    removed = []
    for entry in Path(folder).glob(f"{glob_escape(stem)}.*"):
        if entry.suffix in (".nbi", ".nbc"):
            try:
                if entry.is_dir() and not entry.is_symlink():
                    shutil.rmtree(entry)
                else:
                    entry.unlink(missing_ok=True)
                removed.append(entry.name)
            except OSError:
                pass
    text = str(exc).strip().splitlines()
    warn_once(f"palpate: dropped a broken compiled-code cache entry in {folder} ({type(exc).__name__}: "
              f"{text[0] if text else ''}; removed {', '.join(removed) or 'nothing'}); recompiling")


def glob_escape(text: str) -> str:
    return re.sub(r"([*?\[])", r"[\1]", text)


class GuardedCache(FunctionCache):
    """Numba's per-function disk cache, where a broken entry is dropped and a failed write only warns.

    Loading: any error reading the index or the data (truncated, garbage, a folder in
    the file's place, unreadable) deletes the entry with a :class:`CacheWarning`, and
    the function is compiled again. Saving: an ``OSError`` (a full disk, a read-only
    folder) gives a :class:`CacheWarning` and the compiled code is used without being cached.
    """

    def load_overload(self, sig, target_context):
        try:
            return super().load_overload(sig, target_context)
        except Exception as exc:  # noqa: BLE001 - any unreadable entry is dropped and compiled anew
            drop_entries(Path(self._cache_path), self._cache_file._index_name[:-len(".nbi")], exc)
            return None

    def save_overload(self, sig, data):
        try:
            super().save_overload(sig, data)
        except OSError as exc:
            warn_once(f"palpate: cannot write compiled code to {self._cache_path} ({exc.strerror or exc}); "
                      "running it without caching it on disk")


class _Locator:
    """What numba's cache asks of a locator, for a folder chosen by palpate."""

    def __init__(self, folder: str, py_file: str):
        self._cache_path = folder
        self._py_file = py_file

    def ensure_cache_path(self) -> None:
        os.makedirs(self._cache_path, exist_ok=True)

    def get_cache_path(self) -> str:
        return self._cache_path


class _IdentityImpl(CompileResultCacheImpl):
    def __init__(self, py_func, locator: _Locator, filename_base: str):  # noqa: D107 - no source-file locator
        self._lineno = py_func.__code__.co_firstlineno
        self._locator = locator
        self._filename_base = filename_base


class IdentityCache(GuardedCache):
    """A disk cache of one compiled copy, keyed by palpate's identity of it (not its source file).

    Entries live in ``<cache>/kernels`` as ``<name>-<identity>.pyXY.nbi/.nbc``; the
    index is stamped with the identity and numba's version, and its key is the
    signature, the target machine and the identity.
    """

    def __init__(self, py_func, identity: str, folder: Path):  # noqa: D107 - bypasses numba's source locator
        self._name = repr(py_func)
        self._py_func = py_func
        self._identity = identity
        name = re.sub(r"[^A-Za-z0-9_]", "_", getattr(py_func, "__qualname__", "fn"))[:60]
        base = f"{name}-{identity[:24]}-{symbol_names.SCHEME}.py{sys.version_info[0]}{sys.version_info[1]}"
        self._impl = _IdentityImpl(py_func, _Locator(str(folder), py_func.__code__.co_filename), base)
        self._cache_path = str(folder)
        self._cache_file = IndexDataCacheFile(cache_path=self._cache_path, filename_base=base,
                                              source_stamp=("palpate identity", identity))
        self.enable()

    def _index_key(self, sig, codegen):
        return (sig, codegen.magic_tuple(), ("palpate identity", self._identity, symbol_names.SCHEME))


# -- identity -----------------------------------------------------------------------------

_LIBRARY_ROOTS = tuple(sorted({
    os.path.realpath(path) + os.sep
    for path in (sysconfig.get_paths().get(k) for k in ("stdlib", "platstdlib", "purelib", "platlib")) if path
}))
_ADDRESS = re.compile(r"0x[0-9a-fA-F]{4,}")
_file_digests: dict[str, tuple[int, int, str]] = {}
_pinned: dict[int, object] = {}
_SIMPLE = (type(None), bool, int, float, complex, str, bytes, np.generic)


def safe_name(text: str) -> str:
    """``text`` reduced to identifier characters and dots, for comments of generated code."""
    return re.sub(r"[^A-Za-z0-9_.]", "_", str(text))[:120] or "_"


def _file_digest(path: str) -> str:
    try:
        st = os.stat(path)
    except (OSError, ValueError):
        return "no-file"
    memo = _file_digests.get(path)
    if memo is not None and memo[:2] == (st.st_mtime_ns, st.st_size):
        return memo[2]
    try:
        with open(path, "rb") as fh:
            digest = hashlib.sha256(fh.read()).hexdigest()
    except OSError:
        return "unreadable"
    _file_digests[path] = (st.st_mtime_ns, st.st_size, digest)
    return digest


def _code_names(code) -> set[str]:
    names = set(code.co_names)
    for const in code.co_consts:
        if isinstance(const, types.CodeType):
            names |= _code_names(const)
    return names


def _code_digest(code, h) -> None:
    h.update(code.co_code)
    h.update(repr((code.co_names, code.co_varnames, code.co_freevars, code.co_cellvars, code.co_argcount,
                   code.co_kwonlyargcount, code.co_flags)).encode())
    for const in code.co_consts:
        if isinstance(const, types.CodeType):
            h.update(b"code:")
            _code_digest(const, h)
        else:
            h.update(f"{type(const).__name__}:{const!r};".encode())


def is_library(obj) -> bool:
    """An object defined by an installed library or the standard library, not by palpate or the user.

    Its name identifies it (it changes only with a reinstall, and the numba
    version is part of the loop's name); palpate's own helpers are always hashed.
    """
    module_name = str(getattr(obj, "__module__", "") or "")
    if not module_name or module_name.split(".")[0] == "palpate":
        return False
    code = getattr(getattr(obj, "py_func", obj), "__code__", None)
    filename = getattr(code, "co_filename", None)
    if filename is None:
        module = sys.modules.get(module_name)
        if module is None:
            return False
        filename = getattr(module, "__file__", None)
        if filename is None:
            return module_name in sys.builtin_module_names
    return os.path.realpath(filename).startswith(_LIBRARY_ROOTS)


def _is_user_function(obj) -> bool:
    """A compiled or plain Python function that palpate hashes (and, if compiled, copies)."""
    if isinstance(obj, Dispatcher) or inspect.isfunction(obj):
        return not is_library(getattr(obj, "py_func", obj))
    return False


def _registered(py) -> bool:
    """Whether ``py``'s module is in sys.modules with ``py``'s globals (numba can rebuild it from a cache)."""
    module = sys.modules.get(getattr(py, "__module__", None) or "")
    return module is not None and getattr(module, "__dict__", None) is getattr(py, "__globals__", None)


class Fingerprint:
    """Digests of kernels and of the values they read, memoized for one compile."""

    def __init__(self):
        self.functions: dict[int, str] = {}
        self.cachable: dict[int, bool] = {}
        self.active: set[int] = set()
        self._stack: list[int] = []
        self._namespaces: set[int] = set()

    def function(self, fn) -> str:
        py = getattr(fn, "py_func", fn)
        key = id(py)
        if key in self.functions:
            return self.functions[key]
        if key in self.active:
            return f"recursive:{safe_name(getattr(py, '__qualname__', '?'))}"
        code = getattr(py, "__code__", None)
        if code is None:
            return self.opaque(fn)
        self.active.add(key)
        self._stack.append(key)
        self.cachable[key] = _registered(py)
        h = hashlib.sha256()
        h.update(f"{getattr(py, '__module__', None)}.{getattr(py, '__qualname__', None)}|".encode())
        options = getattr(fn, "targetoptions", None)
        if options:
            h.update(repr(sorted((k, repr(v)) for k, v in options.items())).encode())
        h.update(f"|compiled:{isinstance(fn, Dispatcher)}".encode())
        _code_digest(code, h)
        h.update(b"|defaults:" + self.value(getattr(py, "__defaults__", None)).encode())
        h.update(b"|kwdefaults:" + self.value(sorted((getattr(py, "__kwdefaults__", None) or {}).items())).encode())
        names = _code_names(code)
        for name, cell in zip(code.co_freevars, getattr(py, "__closure__", None) or ()):
            try:
                content = cell.cell_contents
            except ValueError:
                h.update(f"|cell {name}: empty".encode())
                continue
            h.update(f"|cell {name}: {self.value(content, names)}".encode())
        scope = getattr(py, "__globals__", {})
        for name in sorted(names):
            if name in scope:
                h.update(f"|global {name}: {self.value(scope[name], names)}".encode())
        h.update(f"|file: {_file_digest(code.co_filename)}".encode())
        self.active.discard(key)
        self._stack.pop()
        if self._stack and not self.cachable[key]:
            self.cachable[self._stack[-1]] = False
        digest = h.hexdigest()
        self.functions[key] = digest
        return digest

    def opaque(self, obj) -> str:
        text = repr(obj)
        if _ADDRESS.search(text) is None:
            return f"{type(obj).__module__}.{type(obj).__qualname__}:{text}"
        if is_library(obj) and hasattr(obj, "__qualname__"):
            return f"library:{obj.__module__}.{obj.__qualname__}"
        _pinned[id(obj)] = obj
        return f"object:{type(obj).__qualname__}@{id(obj)}"

    def _attributes(self, obj, names: set[str] | None) -> str:
        """The values of the attributes of a module or class that the code names (``consts.GAIN``, ``Off.KP``)."""
        if id(obj) in self._namespaces:
            return "recursive"
        self._namespaces.add(id(obj))
        try:
            parts = []
            space = vars(obj) if isinstance(obj, type) else obj.__dict__
            for a in sorted(names or ()):
                if a not in space:
                    continue
                v = space[a]
                if isinstance(obj, type) and not isinstance(v, (*_SIMPLE, tuple, list, np.ndarray, enum.Enum)) \
                        and not _is_user_function(v):
                    continue  # methods, properties, descriptors: not values numba reads as constants
                parts.append(f"{a}={self.value(v, names)}")
            return ";".join(parts)
        finally:
            self._namespaces.discard(id(obj))

    def value(self, obj, names: set[str] | None = None) -> str:
        if isinstance(obj, enum.Enum):
            return f"enum:{type(obj).__module__}.{type(obj).__qualname__}.{obj.name}={self.value(obj.value)}"
        if isinstance(obj, _SIMPLE):
            return f"{type(obj).__name__}:{obj!r}"
        if isinstance(obj, np.ndarray):
            data = hashlib.sha256(np.ascontiguousarray(obj).tobytes()).hexdigest()
            return f"ndarray:{obj.dtype.str}:{obj.shape}:{data}"
        if isinstance(obj, (tuple, list)):
            return f"{type(obj).__qualname__}({','.join(self.value(v) for v in obj)})"
        if isinstance(obj, types.ModuleType):
            if is_library(obj) and not any(_is_user_function(getattr(obj, a, None)) for a in names or ()):
                return f"module:{obj.__name__}"
            return f"module:{obj.__name__}[{self._attributes(obj, names)}]"
        if isinstance(obj, Dispatcher) or inspect.isfunction(obj):
            if is_library(getattr(obj, "py_func", obj)):
                return f"library:{getattr(obj, '__module__', '?')}.{getattr(obj, '__qualname__', '?')}"
            digest = self.function(obj)
            inner = id(getattr(obj, "py_func", obj))
            if self._stack and not self.cachable.get(inner, True):
                self.cachable[self._stack[-1]] = False
            return f"function:{digest}"
        if isinstance(obj, type):
            head = f"type:{obj.__module__}.{obj.__qualname__}"
            if issubclass(obj, enum.Enum):
                return head + "{" + ",".join(f"{m.name}={self.value(m.value)}" for m in obj) + "}"
            if is_library(obj):
                return head
            return head + "[" + self._attributes(obj, names) + "]"
        return self.opaque(obj)


def kernel_cachable(fn, memo: Fingerprint) -> bool:
    """After :func:`kernel_fingerprint` with ``memo``: whether ``fn`` and its callees may use the disk cache."""
    if fn is None:
        return True
    return memo.cachable.get(id(getattr(fn, "py_func", fn)), True)


def kernel_fingerprint(fn, memo: Fingerprint | None = None) -> str:
    """The identity of a kernel: ``<sanitized module.qualname>:<digest>``, ``"-"`` for None.

    Equal for two kernels only when numba would compile the same code for both
    (see the module's docstring: code, defaults, closure cells, global values
    read, source file, callees).
    """
    if fn is None:
        return "-"
    py = getattr(fn, "py_func", fn)
    name = safe_name(f"{getattr(py, '__module__', '?')}.{getattr(py, '__qualname__', '?')}")
    return f"{name}:{(memo or Fingerprint()).function(fn)[:32]}"


# -- fresh copies ---------------------------------------------------------------------------

_copies: dict[tuple[str, str], object] = {}
"""Per (identity, role): the compiled copy of a function, shared by every loop of this process."""


def _options(fn) -> dict:
    options = dict(getattr(fn, "targetoptions", None) or {})
    options.pop("cache", None)
    options.pop("nopython", None)
    return options


class _Copier:
    """Builds the copies of one call graph, its callees first reached through globals, module attributes, cells."""

    def __init__(self, memo: Fingerprint):
        self.memo = memo
        self.folder: Path | None = None
        self._modules: dict[int, types.ModuleType] = {}

    def _kernel_folder(self) -> Path:
        if self.folder is None:
            self.folder = cache_dir() / "kernels"
        return self.folder

    def copy(self, fn, role: str):
        """The compiled copy of ``fn``: ``role`` "inline" (inlined into the loop) or "call" (its own function)."""
        py = getattr(fn, "py_func", fn)
        digest = self.memo.function(fn)
        key = (digest, role)
        found = _copies.get(key)
        if found is not None:
            return found
        code = py.__code__
        scope: dict = {}
        cells = tuple(types.CellType() for _ in code.co_freevars) if py.__closure__ is not None else None
        twin = types.FunctionType(code, scope, py.__name__, py.__defaults__, cells)
        twin.__kwdefaults__ = py.__kwdefaults__
        twin.__qualname__ = py.__qualname__
        twin.__module__ = py.__module__
        twin.__doc__ = py.__doc__
        if role == "inline":
            compiled = numba.njit(inline="always")(twin)
        else:
            compiled = numba.njit(**_options(fn))(twin)
            if self.memo.cachable.get(id(py), True) and not digest.startswith("recursive:"):
                compiled._cache = IdentityCache(twin, digest, self._kernel_folder())
            else:
                compiled._cache = NullCache()
        _copies[key] = compiled  # before the callees: a recursive call finds it
        names = _code_names(code)
        scope.update(py.__globals__)
        for name in names:
            if name in scope:
                scope[name] = self.replace(scope[name], names)
        for cell, original in zip(cells or (), py.__closure__ or ()):
            try:
                cell.cell_contents = self.replace(original.cell_contents, names)
            except ValueError:
                pass
        return compiled

    def replace(self, value, names: set[str]):
        """What a copy's global or cell holds: the copy of a compiled user function, else ``value``."""
        if isinstance(value, Dispatcher):
            return self.copy(value, "call") if _is_user_function(value) else value
        if isinstance(value, types.ModuleType):
            hits = [a for a in names if isinstance(getattr(value, a, None), Dispatcher)
                    and _is_user_function(getattr(value, a))]
            if not hits:
                return value
            proxy = self._modules.get(id(value))
            if proxy is None:
                proxy = types.ModuleType(value.__name__)
                proxy.__dict__.update(value.__dict__)
                self._modules[id(value)] = proxy
                for a in hits:
                    setattr(proxy, a, self.copy(getattr(value, a), "call"))
            return proxy
        return value


def compiled_copy(fn, role: str, memo: Fingerprint | None = None):
    """The copy of kernel ``fn`` the loop binds: inlined (``role="inline"``) or called (``"call"``).

    Its globals and closure cells hold the copies of every compiled user function it
    reaches, each compiled once per identity in this process and cached on disk by its
    identity, so no stale compiled code of the user's own dispatchers is ever served.
    Without JIT (``NUMBA_DISABLE_JIT=1``) or for a library function, ``fn`` itself.
    """
    if fn is None or numba.config.DISABLE_JIT:
        return fn
    py = getattr(fn, "py_func", fn)
    if not inspect.isfunction(py):
        return fn
    if is_library(py):
        return numba.njit(inline="always")(py) if role == "inline" else fn
    memo = memo or Fingerprint()
    return _Copier(memo).copy(fn, role)
