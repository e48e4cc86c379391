"""The real executables as subprocesses on one domain, with their logs; standard library only."""
from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import vibsync_ros

STOP_TIMEOUT = 10.0
"""Wall time a process gets to end after SIGINT before it is killed [s]."""
LOG_TAIL = 3000
"""Characters of a log shown with a failure."""


def ros_environment(domain_id: int, base: dict | None = None) -> dict:
    """Environment of a subprocess on ``domain_id``: discovery on this host only (unless the user set
    ROS_AUTOMATIC_DISCOVERY_RANGE), message fields type-checked, unbuffered output."""
    env = dict(os.environ if base is None else base)
    env.update(ROS_DOMAIN_ID=str(domain_id), ROS_PYTHON_CHECK_FIELDS="1", PYTHONUNBUFFERED="1")
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    return env


def executable(name: str, module: str) -> list[str]:
    """The console script ``name`` (next to sys.executable, else on PATH), else ``python -m module``."""
    beside = Path(sys.executable).with_name(name)
    if beside.is_file() and os.access(beside, os.X_OK):
        return [str(beside)]
    found = shutil.which(name)
    return [found] if found else [sys.executable, "-m", module]


class RosProcess:
    """A real executable on ``domain_id``, its output in ``log_dir``/<name><suffix>-<domain>.log.

    ``stop`` sends a signal and returns (exit code or None when it had to be killed, seconds it took).
    """

    def __init__(self, name: str, module: str, ros_args=(), domain_id: int = 0, log_dir: Path | str = ".",
                 args=(), name_suffix: str = "", cwd: Path | str | None = None):
        self.name = name
        self.log_path = Path(log_dir) / f"{name}{name_suffix}-{domain_id}.log"
        self.log_file = self.log_path.open("w")
        self.command = executable(name, module) + list(args) + ["--ros-args", *ros_args]
        env = ros_environment(domain_id)
        if self.command[0] == sys.executable:   # python -m: the package as imported here
            source = str(Path(vibsync_ros.__file__).resolve().parents[1])
            env["PYTHONPATH"] = os.pathsep.join([source, *filter(None, [env.get("PYTHONPATH")])])
        self.process = subprocess.Popen(self.command, env=env, cwd=cwd or log_dir, stdout=self.log_file,
                                        stderr=subprocess.STDOUT)
        self.exit_code: int | None = None
        self._stopped_by = ("SIGINT", STOP_TIMEOUT)   # (signal, timeout [s]) of the last stop

    @property
    def running(self) -> bool:
        return self.process.poll() is None

    def stop(self, signum=signal.SIGINT, timeout: float = STOP_TIMEOUT) -> tuple[int | None, float]:
        start = time.monotonic()
        if self.process.poll() is None:
            self.process.send_signal(signum)
        try:
            code = self.process.wait(timeout)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()
            code = None
        if not self.log_file.closed:
            self.log_file.close()
        self.exit_code, self._stopped_by = code, (signal.Signals(signum).name, timeout)
        return code, time.monotonic() - start

    def log(self) -> str:
        if not self.log_file.closed:
            self.log_file.flush()
        return self.log_path.read_text(errors="replace")

    def tail(self, characters: int = LOG_TAIL) -> str:
        """The end of the log, for a failure message."""
        return f"--- last lines of {self.log_path} ---\n{self.log()[-characters:]}"

    def problem(self) -> str:
        """After ``stop``: '' for a clean end (exit code 0, no traceback in the log), else what went wrong."""
        text = self.log()
        if self.exit_code != 0:
            signal_name, timeout = self._stopped_by
            what = f"did not end within {timeout:g} s of {signal_name} (killed)" if self.exit_code is None else \
                f"exited with code {self.exit_code}"
        elif "Traceback (most recent call last)" in text:
            what = "printed a traceback"
        else:
            return ""
        return f"{self.name} ({' '.join(self.command)}) {what}\n{self.tail()}"
