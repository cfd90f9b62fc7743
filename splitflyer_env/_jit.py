"""The one numba decorator of the package: on-disk caching when possible, in memory otherwise.

Every compiled function of :mod:`splitflyer_env` is built with :func:`jit`. The kernels compile
on their **first call** (on 2 cores about 30 s for a single env, one to two minutes more for the
parallel builds; once per machine): numba writes the machine code to its on-disk cache and later
processes load it in well under a second.

Where the cache lives (numba's own rules, first that is writable):

1. ``$NUMBA_CACHE_DIR`` if set;
2. ``__pycache__/`` next to each source file (inside the installed package);
3. ``$XDG_CACHE_HOME/numba`` or ``~/.cache/numba``.

numba's ``cache=True`` raises ``RuntimeError`` *when the decorator runs* (that is, at import) if
none of these is writable, e.g. a read-only site-packages with a read-only ``$HOME``, even when
a warm cache was shipped. This module decides once, at import, whether caching is possible
(:data:`CACHE_ENABLED`); if not, every kernel compiles in memory at every start, with one
:class:`JitCacheWarning` that names the reason and the fix (point ``NUMBA_CACHE_DIR`` at a
writable directory).

A real compilation (no cache hit) is announced once per process by a record on the
``splitflyer_env`` logger (level WARNING, so Python prints it to stderr unless logging is
configured otherwise; silence it with ``logging.getLogger("splitflyer_env").setLevel(logging.ERROR)``),
so a first ``env.step`` that takes 10 s says why. It is a log record, not a Python warning.
"""

from __future__ import annotations

import logging
import warnings

import numba as nb
from numba.core import event as _nb_event

__all__ = ["jit", "entry_point", "CACHE_ENABLED", "CACHE_PROBLEM", "JitCacheWarning", "cache_location"]

_log = logging.getLogger("splitflyer_env")

# Options shared by every kernel of the package (error_model="numpy": 1/0 -> inf, not an exception).
_BASE_OPTIONS = dict(nogil=True, error_model="numpy")


class JitCacheWarning(UserWarning):
    """numba's on-disk cache is unavailable: the kernels compile in memory at every start."""


def _probe_function():  # pragma: no cover - only its dispatcher is built, never called
    return 0


def _probe() -> tuple[bool, str | None, str | None]:
    """(caching works, why not, cache directory) for a function of this package.

    Builds (does not compile) one cached dispatcher, exactly as every kernel will be built.
    """
    try:
        disp = nb.njit(cache=True, **_BASE_OPTIONS)(_probe_function)
    except Exception as err:  # numba: RuntimeError("cannot cache function ...: no locator available")
        return False, f"{type(err).__name__}: {err}", None
    try:  # numba internals, only to name the directory in messages
        path = disp._cache._cache_path
    except Exception:
        path = None
    return True, None, path


CACHE_ENABLED, CACHE_PROBLEM, _CACHE_PATH = _probe()


def cache_location() -> str | None:
    """Directory of the on-disk cache of the package's top-level kernels (``None``: no cache)."""
    return _CACHE_PATH if CACHE_ENABLED else None


def _warn_no_cache(reason: str) -> None:
    warnings.warn(
        "splitflyer_env: numba's on-disk cache is unavailable, so the kernels compile in memory at "
        f"every start (about 30 s at first use in each process, more for vector envs). Reason: {reason}. "
        "Fix: set NUMBA_CACHE_DIR to a writable directory (e.g. export NUMBA_CACHE_DIR=/tmp/numba-cache), "
        "or make the package's __pycache__ or ~/.cache writable.",
        JitCacheWarning,
        stacklevel=3,
    )


if not CACHE_ENABLED:
    _warn_no_cache(CACHE_PROBLEM)


def jit(**options):
    """``numba.njit`` with the package's options and caching when it is possible.

    ``jit()(fn)`` or ``jit(parallel=True)(fn)``; extra ``options`` go to ``numba.njit``. A
    decorator that still fails to set up its cache (e.g. one subpackage directory is read-only)
    falls back to an in-memory build of that function, with the same single warning.
    """
    opts = dict(_BASE_OPTIONS)
    opts.update(options)

    def decorate(fn):
        global CACHE_ENABLED, CACHE_PROBLEM
        if CACHE_ENABLED:
            try:
                return nb.njit(cache=True, **opts)(fn)
            except RuntimeError as err:  # no writable cache locator for this source file
                CACHE_ENABLED, CACHE_PROBLEM = False, f"RuntimeError: {err}"
                _warn_no_cache(CACHE_PROBLEM)
        return nb.njit(cache=False, **opts)(fn)

    return decorate


# --------------------------------------------------------------------------- first-compile notice
class _FirstCompileNotice(_nb_event.Listener):
    """Logs once per process when a kernel of this package really compiles (no cache hit)."""

    def __init__(self):
        self.done = False

    def on_start(self, event):
        if self.done:
            return
        try:
            module = event.data["dispatcher"].py_func.__module__
        except Exception:
            return
        if not module.startswith("splitflyer_env"):
            return
        self.done = True
        if CACHE_ENABLED:
            where = f"cached in {_CACHE_PATH} afterwards" if _CACHE_PATH else "cached on disk afterwards"
            _log.warning("splitflyer_env: compiling the numba kernels on first use (about 30 s for a single env, one to two minutes more for a vector env; once; %s)", where)
        else:
            _log.warning(
                "splitflyer_env: compiling the numba kernels in memory (about 30 s for a single env, in every process: "
                "no on-disk cache, see the JitCacheWarning; set NUMBA_CACHE_DIR to a writable directory)"
            )

    def on_end(self, event):
        pass


try:
    _nb_event.register("numba:compile", _FirstCompileNotice())
except Exception:  # pragma: no cover - numba without the event API: no notice, nothing else changes
    pass


def entry_point(dispatcher, *args):
    """``dispatcher``'s build for exactly the numba types of ``args`` (compiled, or loaded from the
    cache, now), to be called without numba's dispatcher, whose type resolution costs about 2 k
    instructions a call plus about 0.7 k per array argument (more for a StructRef plan): as much
    as a small kernel's work at one world. The entry point unboxes its arguments as its signature
    says and checks their dtype only, not their ndim or layout: call it only with arguments of
    exactly these types (the engine's own arrays and plans; a caller checks anything else).
    Returns the dispatcher itself where this numba has no such entry point."""
    sig = tuple(nb.typeof(a) for a in args)
    try:
        dispatcher.compile(sig)
        return dispatcher.overloads[sig].entry_point
    except (AttributeError, KeyError):  # pragma: no cover - another numba's internals: its dispatcher then
        return dispatcher
