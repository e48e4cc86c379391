"""numba for the model's compiled code, without the BLAS probe that costs a third of a start-up, with a cache
that follows every compiled source (``drop_stale_cache``), and its source run by the interpreter while it
compiles in the background (``Background``).

numba's CPU target imports numba.np.arraymath when the first compiled function is called or
loaded from the cache, and that module imports scipy.linalg (0.15-0.25 s of CPU, more than
numpy and numba themselves) only to decide whether np.correlate and np.convolve use BLAS.
The model's compiled code calls neither. Importing arraymath here, with that probe failing,
makes those two use numba's own loop; np.dot and np.linalg still import scipy's BLAS when
code that uses them is first compiled (test/test_sim_cli.py: np.dot). Modules that import this one
before the first compiled call (estimator.py: the node, vibsync-sim, vibsync-sweep) start
without scipy.
"""
from __future__ import annotations

import hashlib
import sys
import threading
import types
from pathlib import Path
from typing import Callable

import numba
from numba.core.dispatcher import Dispatcher

_BLAS = "scipy.linalg.cython_blas"

if "numba.np.arraymath" not in sys.modules and _BLAS not in sys.modules:
    sys.modules[_BLAS] = None  # "import scipy.linalg.cython_blas" raises ImportError
    try:
        import numba.np.arraymath  # noqa: F401
    finally:
        del sys.modules[_BLAS]

SOURCES_STAMP = "vibsync_sources.sha256"
"""File in the model's __pycache__ holding the digest of the model's sources its cached machine code was built from."""


def drop_stale_cache(folder: Path) -> bool:
    """Remove numba's cached machine code (``*.nbi``, ``*.nbc``) from ``folder``/__pycache__ unless it was written
    for the ``*.py`` files of ``folder`` as they are now (SOURCES_STAMP); returns whether it removed any.

    numba checks the source file of each cached function, not those of the compiled functions it calls: after a
    change to drive.py alone (an editable install after a git pull), fast.py's cached step would still run the old
    drive. The model's sources are one unit here: a change to any of them recompiles all of it once. A folder that
    cannot be written is left as it is (numba then caches elsewhere, and an installer rewrites every file).
    """
    cache = folder / "__pycache__"
    digest = hashlib.sha256(b"".join(path.read_bytes() for path in sorted(folder.glob("*.py")))).hexdigest()
    stamp = cache / SOURCES_STAMP
    try:
        if stamp.read_text() == digest:
            return False
    except (OSError, ValueError):   # none yet, unreadable, or not text: the cache is of unknown sources
        pass
    try:
        stale = [path for pattern in ("*.nbi", "*.nbc") for path in cache.glob(pattern)]
        for path in stale:
            path.unlink(missing_ok=True)
        cache.mkdir(exist_ok=True)
        stamp.write_text(digest)
    except OSError:
        return False
    return bool(stale)


drop_stale_cache(Path(__file__).resolve().parent)


def interpreted(function, compiled=()):
    """``function``'s Python source run by the interpreter, and so every compiled function it calls through its
    module's globals, recursively; the dispatchers in ``compiled`` are called compiled.

    The same statements on the same floats (IEEE double either way) as the compiled code, for the time it
    compiles. A function that is not compiled (NUMBA_DISABLE_JIT=1) is returned as it is.
    """
    made: dict[int, Callable] = {}

    def convert(dispatcher):
        if not isinstance(dispatcher, Dispatcher) or any(dispatcher is keep for keep in compiled):
            return dispatcher
        if id(dispatcher) not in made:
            source = dispatcher.py_func
            names = dict(source.__globals__)
            made[id(dispatcher)] = types.FunctionType(source.__code__, names, source.__name__, source.__defaults__,
                                                      source.__closure__)
            for name in source.__code__.co_names:
                if isinstance(names.get(name), Dispatcher):
                    names[name] = convert(names[name])
        return made[id(dispatcher)]

    return convert(function)


class Background:
    """``warm_up()`` in a daemon thread: it calls the compiled functions, which compiles them (or loads them from
    numba's cache); meanwhile ``pick`` gives their interpreted source.

    numba compiles one function at a time (its compiler lock): a call that needs a function compiled while the
    thread compiles another one waits for it. So the interpreted sources call no compiled function but those in
    ``compiled``, which ``warm_up`` compiles first (a call waits for them).
    """

    def __init__(self, warm_up: Callable[[], None], name: str, compiled=(), start: bool = True):
        """``start`` False: the thread starts at ``start()``."""
        self.done = threading.Event()
        self.error: BaseException | None = None
        self.looked = threading.Event()   # set by warm_up once it knows ``from_cache``
        self.from_cache = False           # the machine code was in numba's cache: a call loads it at once
        self._compiled = compiled
        self._interpreted: dict[int, Callable] = {}
        self._thread = threading.Thread(target=self._run, args=(warm_up,), name=name, daemon=True)
        if start:
            self.start()

    def start(self) -> None:
        self._thread.start()

    def _run(self, warm_up: Callable[[], None]) -> None:
        try:
            warm_up()
        except BaseException as error:  # noqa: B036 - handed to the caller at its next pick
            self.error = error
        finally:
            self.done.set()

    def pick(self, dispatcher) -> Callable:
        """``dispatcher`` once ``warm_up`` is done, else its interpreted source; an error of ``warm_up`` is raised
        here (at every pick after it)."""
        if not self.done.is_set():
            key = id(dispatcher)
            if key not in self._interpreted:
                self._interpreted[key] = interpreted(dispatcher, self._compiled)
            return self._interpreted[key]
        if self.error is not None:
            raise RuntimeError(f"compiling the model failed: {type(self.error).__name__}: {self.error}") \
                from self.error
        return dispatcher


active: Background | None = None
"""This process's Background, if it started one (precompile.background)."""


def current(dispatcher):
    """``dispatcher``, or its interpreted source while ``active`` compiles (for compiled code called from Python
    that no ``compiler`` argument reaches: stability's Floquet table at the twin's start); with the machine code
    in the cache (``from_cache``) the dispatcher, which loads it on its first call."""
    if active is None:
        return dispatcher
    active.looked.wait()
    return dispatcher if active.from_cache else active.pick(dispatcher)


__all__ = ["Background", "active", "current", "interpreted", "numba"]
