"""Test-only: serve vibsync_ros.model.estimator from the stand-in while the real module is absent."""
import importlib.abc
import importlib.util
import sys
from pathlib import Path

_STANDIN = Path(__file__).with_name("estimator_standin.py")


class _Finder(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name != "vibsync_ros.model.estimator" or any(
                (Path(p) / "estimator.py").is_file() for p in (path or [])):
            return None
        return importlib.util.spec_from_file_location(name, _STANDIN)


sys.meta_path.append(_Finder())
