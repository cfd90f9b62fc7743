"""Generic state capture / restore of the engine objects (env core, rig, simulator, controllers).

Used by the envs' ``get_state`` / ``set_state`` and by pickling / ``copy.deepcopy`` of the task
core. Nothing here lists fields: :func:`capture` walks an object's attributes, so a state array
added to any engine class later is covered without touching this module.

Rules, per attribute of an *engine object* (an instance of a ``splitflyer_env`` class that is not
a frozen dataclass):

* a writable ``numpy`` array: copied; restored **in place** (``live[...] = saved``), so views of it
  (e.g. ``Simulator.wind`` into its exogenous-input block) stay views. Read-only arrays are
  constants (e.g. the precomputed reference table) and are skipped; so are the names a class
  lists in ``_STATE_CONSTANTS``;
* a ``numpy.random.Generator``: its bit generator's state (and, for a subclass such as
  :class:`~splitflyer_env.task._rng.PerWorldNormal`, its attributes too);
* another engine object, or a list / tuple of them: walked recursively (an object reached twice
  is captured once);
* anything else (numbers, strings, frozen parameter dataclasses, lists of them): copied by value.

:func:`restore` checks the whole snapshot against the live object first (same classes, array
shapes and dtypes) and raises ``ValueError`` naming the first mismatch before changing anything.
"""

from __future__ import annotations

import copy
import dataclasses
import enum
import types

import numpy as np

_PKG = "splitflyer_env"
_ATOMS = (type(None), bool, int, float, complex, str, bytes, slice, range, type, np.generic, enum.Enum,
          types.FunctionType, types.BuiltinFunctionType, types.MethodType)

# tags of captured values
_ARRAY, _RNG, _OBJ, _SEQ, _VALUE, _SEEN = "array", "rng", "obj", "seq", "value", "seen"


def _is_frozen_dataclass(v) -> bool:
    return dataclasses.is_dataclass(v) and not isinstance(v, type) and v.__dataclass_params__.frozen


def is_engine_object(v) -> bool:
    """An instance of a package class with mutable attributes (walked, not copied by value)."""
    return (type(v).__module__.startswith(_PKG) and hasattr(v, "__dict__") and not isinstance(v, type)
            and not _is_frozen_dataclass(v) and not isinstance(v, enum.Enum))


def copy_value(v):
    """A copy of a plain value that shares nothing mutable with ``v`` (immutables by reference)."""
    if isinstance(v, _ATOMS) or _is_frozen_dataclass(v):
        return v
    if type(v) is list:
        return [copy_value(x) for x in v]
    if type(v) is tuple:
        return tuple(copy_value(x) for x in v)
    if type(v) is dict:
        return {k: copy_value(x) for k, x in v.items()}
    if isinstance(v, np.ndarray):
        return v.copy()
    return copy.deepcopy(v)


def capture_rng(g: np.random.Generator | None):
    """The state of a generator (or None), as a plain picklable value."""
    if g is None:
        return None
    return (type(g.bit_generator).__name__, copy.deepcopy(g.bit_generator.state))


def restore_rng(live: np.random.Generator | None, saved) -> np.random.Generator | None:
    """Put ``saved`` (from :func:`capture_rng`) into ``live`` in place; a new generator if ``live``
    is None or has another bit generator. Returns the generator to keep."""
    if saved is None:
        return None
    name, state = saved
    if live is None or type(live.bit_generator).__name__ != name:
        live = np.random.Generator(getattr(np.random, name)())
    live.bit_generator.state = copy.deepcopy(state)
    return live


def _constants(obj) -> frozenset:
    return frozenset(getattr(type(obj), "_STATE_CONSTANTS", ()))


def capture(obj, _seen: set | None = None) -> dict:
    """Snapshot of engine object ``obj``: ``{attribute: (tag, payload)}`` (see the module docstring)."""
    seen = set() if _seen is None else _seen
    seen.add(id(obj))
    out = {}
    skip = _constants(obj)
    for name, v in vars(obj).items():
        if name in skip:
            continue
        item = _capture_value(v, seen)
        if item is not None:
            out[name] = item
    return out


def _capture_value(v, seen):
    if isinstance(v, np.ndarray):
        return (_ARRAY, v.copy()) if v.flags.writeable else None
    if isinstance(v, np.random.Generator):
        if id(v) in seen:
            return (_SEEN, None)
        seen.add(id(v))
        attrs = capture(v, seen) if is_engine_object(v) else None
        return (_RNG, (type(v).__name__, capture_rng(v), attrs))
    if is_engine_object(v):
        if id(v) in seen:
            return (_SEEN, None)
        return (_OBJ, (type(v).__name__, capture(v, seen)))
    if type(v) in (list, tuple) and any(is_engine_object(x) or isinstance(x, np.random.Generator) for x in v):
        return (_SEQ, [_capture_value(x, seen) for x in v])
    return (_VALUE, copy_value(v))


def restore(obj, snap: dict, where: str = "") -> None:
    """Restore ``obj`` from ``capture(obj)`` of an object of the same build (ValueError if not)."""
    _check(obj, snap, where or type(obj).__name__, set())
    _apply(obj, snap, set())


def _check(obj, snap, where, seen) -> None:
    if not isinstance(snap, dict):
        raise ValueError(f"state snapshot of {where} must be a dict of attributes, got {type(snap).__name__}")
    seen.add(id(obj))
    for name, item in snap.items():
        path = f"{where}.{name}"
        if not hasattr(obj, name):
            raise ValueError(f"state snapshot does not fit this env: {path} does not exist here")
        _check_value(getattr(obj, name), item, path, seen)


def _check_value(live, item, path, seen) -> None:
    try:
        tag, payload = item
    except (TypeError, ValueError):
        raise ValueError(f"state snapshot entry {path} is malformed: {item!r:.80}") from None
    if tag == _ARRAY:
        if not isinstance(payload, np.ndarray):
            raise ValueError(f"state snapshot entry {path} must be an array, got {type(payload).__name__}")
        if isinstance(live, np.ndarray) and live.flags.writeable and (live.shape != payload.shape
                                                                      or live.dtype != payload.dtype):
            raise ValueError(f"state snapshot does not fit this env: {path} has shape {live.shape} "
                             f"{live.dtype} here, {payload.shape} {payload.dtype} in the snapshot")
    elif tag == _RNG:
        cls, _, attrs = payload
        if attrs is not None:
            if type(live).__name__ != cls:
                raise ValueError(f"state snapshot does not fit this env: {path} is a {type(live).__name__} "
                                 f"here, a {cls} in the snapshot")
            _check(live, attrs, path, seen)
    elif tag == _OBJ:
        cls, attrs = payload
        if type(live).__name__ != cls:
            raise ValueError(f"state snapshot does not fit this env: {path} is a {type(live).__name__} here, "
                             f"a {cls} in the snapshot")
        _check(live, attrs, path, seen)
    elif tag == _SEQ:
        if type(live) not in (list, tuple) or len(live) != len(payload):
            n = len(live) if type(live) in (list, tuple) else type(live).__name__
            raise ValueError(f"state snapshot does not fit this env: {path} has {n} items here, "
                             f"{len(payload)} in the snapshot")
        for i, (x, it) in enumerate(zip(live, payload)):
            _check_value(x, it, f"{path}[{i}]", seen)
    elif tag not in (_VALUE, _SEEN):
        raise ValueError(f"state snapshot entry {path} has an unknown tag {tag!r}")


def _apply(obj, snap, seen) -> None:
    seen.add(id(obj))
    for name, item in snap.items():
        new = _apply_value(getattr(obj, name), item, seen)
        if new is not _KEEP:
            setattr(obj, name, new)


_KEEP = object()


def _apply_value(live, item, seen):
    tag, payload = item
    if tag == _ARRAY:
        if isinstance(live, np.ndarray) and live.flags.writeable and live.shape == payload.shape \
                and live.dtype == payload.dtype:
            live[...] = payload  # in place: views of this array see it
            return _KEEP
        return payload.copy()
    if tag == _RNG:
        _, rng_state, attrs = payload
        if attrs is not None:  # a Generator subclass of ours: same object, its attributes restored
            live.bit_generator.state = copy.deepcopy(rng_state[1])
            _apply(live, attrs, seen)
            return _KEEP
        new = restore_rng(live if isinstance(live, np.random.Generator) else None, rng_state)
        return _KEEP if new is live else new
    if tag == _OBJ:
        _apply(live, payload[1], seen)
        return _KEEP
    if tag == _SEQ:
        out = []
        for x, it in zip(live, payload):
            new = _apply_value(x, it, seen)
            out.append(x if new is _KEEP else new)
        if all(a is b for a, b in zip(out, live)):
            return _KEEP
        return type(live)(out)
    if tag == _SEEN:
        return _KEEP
    return copy_value(payload)


# ----------------------------------------------------------------------------- pickling with views
class KeepsArrayViews:
    """Mixin: pickling / ``deepcopy`` keeps the attribute arrays that are views of another
    attribute array views of it (numpy pickles every array as an independent copy).

    A view is found by memory overlap with an attribute that owns its data, and rebuilt from
    that base with the same offset, shape and strides.
    """

    def __getstate__(self):
        state = dict(self.__dict__)
        # an unpickled array's base may be a bytes buffer: only an array base makes a view
        owners = {k: v for k, v in state.items() if isinstance(v, np.ndarray) and not isinstance(v.base, np.ndarray)}
        views = {}
        for k, v in list(state.items()):
            if not isinstance(v, np.ndarray) or not isinstance(v.base, np.ndarray):
                continue
            for bk, b in owners.items():
                if np.shares_memory(v, b):
                    offset = v.__array_interface__["data"][0] - b.__array_interface__["data"][0]
                    views[k] = (bk, offset, v.shape, v.strides, v.dtype.str)
                    del state[k]
                    break
        state["__array_views__"] = views
        return state

    def __setstate__(self, state):
        state = dict(state)
        views = state.pop("__array_views__", {})
        self.__dict__.update(state)
        for k, (bk, offset, shape, strides, dtype) in views.items():
            setattr(self, k, np.ndarray(shape, dtype=dtype, buffer=state[bk], offset=offset, strides=strides))
