"""Constructor arguments kept as given: what a saved diagram writes for each block.

Every :class:`~palpate.blocks.Block` (and the few plain classes a block takes as an
argument: height maps, stiffness maps, clefts) derives from :class:`RecordsArguments`.
Its ``__init_subclass__`` wraps each class's own ``__init__`` so that an instance
remembers the arguments of the call that made it: the outermost call only, so a
subclass that calls ``super().__init__(...)`` with other arguments is recorded as
the user wrote it. No block writes any code for this.
"""

from __future__ import annotations

import functools
import inspect
import pickle

__all__ = ["RecordsArguments", "recorded_arguments", "unrecorded_reason", "construct"]

_CALL = "_constructor_call"


class _Call:
    """The arguments of one constructor call.

    A copy of the object shares them (they are never changed), so ``copy.deepcopy`` of a block
    costs nothing more. Pickling keeps them when they pickle; when one does not (a closure
    given to a constructor that keeps only what it computed from it), the object still
    pickles, and its copy knows why it cannot be saved to a file.
    """

    __slots__ = ("args", "kw", "lost")

    def __init__(self, args, kw, lost=None):
        self.args, self.kw, self.lost = args, kw, lost

    def __deepcopy__(self, memo):
        return self

    def __copy__(self):
        return self

    def __reduce__(self):
        try:
            pickle.dumps((self.args, self.kw), protocol=pickle.HIGHEST_PROTOCOL)
        except Exception as exc:  # noqa: BLE001 - any reason a value does not pickle
            return _Call, ((), {}, f"its constructor arguments did not survive pickling ({type(exc).__name__}: {exc})")
        return _Call, (self.args, self.kw, self.lost)


class RecordsArguments:
    """Instances remember the arguments of their constructor call (see :func:`recorded_arguments`)."""

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        init = cls.__dict__.get("__init__")
        if init is None or getattr(init, "_records_arguments", False):
            return

        @functools.wraps(init)
        def __init__(self, *args, **kw):
            self.__dict__.setdefault(_CALL, _Call(args, kw))
            init(self, *args, **kw)

        __init__._records_arguments = True
        cls.__init__ = __init__


def recorded_arguments(obj) -> dict | None:
    """The arguments ``obj`` was constructed with, by parameter name, or None if it recorded none.

    Only the arguments given are returned (defaults are left to the class); a
    ``**kw`` catch-all is merged in by name; a ``*args`` parameter maps to the tuple given.
    """
    call = getattr(obj, "__dict__", {}).get(_CALL)
    if call is None or call.lost is not None:
        return None
    args, kw = call.args, call.kw
    signature = inspect.signature(type(obj).__init__)
    bound = signature.bind(obj, *args, **kw)
    out = {}
    for i, (name, value) in enumerate(bound.arguments.items()):
        if i == 0:
            continue  # self
        if signature.parameters[name].kind is inspect.Parameter.VAR_KEYWORD:
            out.update(value)
        else:
            out[name] = value
    return out


def unrecorded_reason(obj) -> str:
    """Why :func:`recorded_arguments` has nothing for ``obj``, in words."""
    call = getattr(obj, "__dict__", {}).get(_CALL)
    if call is None:
        return "it recorded no constructor arguments (was it made without calling its class?)"
    return call.lost or "its constructor arguments are recorded"


def construct(cls, arguments: dict):
    """``cls(...)`` from arguments by name as :func:`recorded_arguments` gives them."""
    parameters = inspect.signature(cls.__init__).parameters
    args, kw = [], {}
    for name, value in arguments.items():
        kind = parameters[name].kind if name in parameters else inspect.Parameter.KEYWORD_ONLY
        if kind is inspect.Parameter.VAR_POSITIONAL:
            args.extend(value)
        elif kind is inspect.Parameter.POSITIONAL_ONLY:
            args.append(value)
        else:
            kw[name] = value
    return cls(*args, **kw)
