"""Where things are installed: ament prefixes, node executables, the config directory."""
import os
import sys
from pathlib import Path


def prefixes():
    """Install prefixes to search, in order: AMENT_PREFIX_PATH, then this interpreter's."""
    out = [Path(p) for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    here = Path(sys.prefix)
    if here not in out:
        out.append(here)
    return out


def find_executable(package: str, executable: str) -> Path:
    """The file ``ros2 run PACKAGE EXECUTABLE`` would run: <prefix>/lib/<package>/<exe>."""
    for prefix in prefixes():
        candidate = prefix / 'lib' / package / executable
        if candidate.is_file() and os.access(candidate, os.X_OK):
            return candidate
    searched = ', '.join(str(p) for p in prefixes())
    raise FileNotFoundError(f'no executable {executable!r} in package {package!r} (searched {searched})')


def list_executables(package: str):
    """Executables a package installs, like ``ros2 pkg executables PACKAGE``."""
    for prefix in prefixes():
        d = prefix / 'lib' / package
        if d.is_dir():
            return sorted(p.name for p in d.iterdir() if p.is_file() and os.access(p, os.X_OK))
    return []
