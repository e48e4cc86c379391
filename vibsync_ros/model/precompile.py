"""The model's compiled code made before it is needed: ``python -m vibsync_ros.model.precompile`` (an install step) or,
for the twin, while it runs (``background``).

numba compiles on the first call and caches the machine code on disk (``cache=True``): after an install, with an
empty cache, the twin's fast path and estimator took ~10 s to compile before it could step. ``background()`` returns
a jit.Background whose thread compiles the closed form in the process (the interpreted fast path calls it; a first
call waits for it, ~1 s); if the cache lacks what ``compile_model`` compiles last (a first start, or one stopped
before its compiling was done), everything else (``compile_model``) in a child process (no contention for this
process's interpreter lock), then loads that from the cache; if it was, it is done. Until then ConveyorSimulation
and SynchronizationEstimator given it as ``compiler`` run their compiled functions' interpreted source
(jit.interpreted); the look-ahead (ros/foresight.py) waits for it. A child that fails leaves the compiling to this
process.
"""
from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
from pathlib import Path

from . import fast, jit, lookahead
from .equations import pack
from .estimator import SynchronizationEstimator, unknown_tables
from .parameters import DEFAULT_PRESET, load_preset
from .simulation import ConveyorSimulation

_background: jit.Background | None = None


def compile_model() -> None:
    """Compile (or load from numba's cache) the fast path, checked against the reference path
    (fast.check_against_reference), the estimator's state machine and the twin's look-ahead (lookahead.py)."""
    parameters = load_preset(DEFAULT_PRESET)
    simulation = ConveyorSimulation(parameters)          # the fast path, checked
    simulation.set_speed_setpoint(50.0)
    simulation.step_sampled(4, 1, 2)                      # the twin's steps with its IMU (imu.py)
    estimator = SynchronizationEstimator(parameters, 0.01, tables=unknown_tables(parameters))
    estimator.update(simulation.sample())
    snapshot = lookahead.Snapshot.of(simulation, estimator=estimator)
    lookahead.forecast(snapshot, horizon=0.05)
    lookahead.trip_outlook(snapshot, rotor=1, horizon=0.05)


def background() -> jit.Background:
    """The model compiling while the caller runs its interpreted source (one per process)."""
    global _background
    if _background is None:
        _background = jit.Background(_compile_aside, "vibsync_ros model compiler", compiled=(fast._state_derivative,),
                                     start=False)
        jit.active = _background
        _background.start()
    return _background


def _compile_aside() -> None:
    work = fast.new_work()
    compiler = _background
    try:
        fast._state_derivative(work[0], 0.0, 0.0, pack(load_preset(DEFAULT_PRESET)), work[1])  # interpreted calls it
        compiler.from_cache = _in_cache(lookahead._slip_time)    # what compile_model compiles last
    finally:
        compiler.looked.set()
    if compiler.from_cache:   # each compiled function loads its code on its first call, as without a compiler
        return
    package_root = str(Path(__file__).resolve().parents[2])
    environment = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, (package_root,
                                                                            os.environ.get("PYTHONPATH")))))
    subprocess.run([sys.executable, "-m", __name__, "--aside", str(os.getpid())], env=environment,
                   stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=False)
    compile_model()


def _exit_with(parent: int) -> None:
    """End this process when ``parent`` has ended (it is then no longer this one's parent)."""
    while os.getppid() == parent:
        time.sleep(0.5)
    os._exit(1)


def _in_cache(dispatcher) -> bool:
    """Whether numba's cache has machine code of ``dispatcher`` for its present source (numba's index file;
    False where that cannot be read)."""
    try:
        return bool(dispatcher._cache._cache_file._load_index())
    except Exception:  # noqa: BLE001 - numba's cache internals changed, or no cache: compile aside
        return False


def main(argv: list[str] | None = None) -> int:
    """``--aside PID``: the child of ``background``, which ends with the process PID."""
    arguments = sys.argv[1:] if argv is None else argv
    if arguments[:1] == ["--aside"]:
        threading.Thread(target=_exit_with, args=(int(arguments[1]),), daemon=True).start()
    compile_model()
    return 0


if __name__ == "__main__":
    sys.exit(main())
