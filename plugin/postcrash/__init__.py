"""postcrash: post-collision recovery of an ego vehicle inside a traffic simulation."""

import hashlib
import os
from pathlib import Path

# Modules no compiled function imports (the MPC's planner is CasADi's and PIQP's): editing
# them leaves the kernels' cache valid.
_NOT_IN_KERNELS = {"sumo", "highway", "batch", "cli.py", "plots.py", "runner.py", "outputs.py",
                   "scenario", "stepping.py", "hosts.py", "paper.py", "__main__.py", "errors.py",
                   "contacts.py", "impact.py", "control/mpc.py"}


def _numba_cache_dir() -> None:
    """Point numba's cache at a folder named by the package's sources.

    numba's cache notices a change in a compiled function's own file, not in one it inlines
    from another module (the kernel inlines the models, the tyres and every control kind), so
    an edited source could run with stale machine code. Keyed by a hash of every source the
    kernels can reach (all but the host adapters, the batch runner and the command line, which
    no kernel imports), a cache is never stale. A caller's own NUMBA_CACHE_DIR is left alone.
    """
    if "NUMBA_CACHE_DIR" in os.environ:
        return
    digest = hashlib.sha256()
    package = Path(__file__).parent
    for source in sorted(package.rglob("*.py")):
        relative = source.relative_to(package)
        if relative.parts[0] not in _NOT_IN_KERNELS and relative.as_posix() not in _NOT_IN_KERNELS:
            digest.update(source.read_bytes())
    home = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    os.environ["NUMBA_CACHE_DIR"] = str(home / "postcrash" / "numba" / digest.hexdigest()[:16])
    import numba.core.config

    numba.core.config.reload_config()


_numba_cache_dir()

from postcrash import hosts  # noqa: E402
from postcrash.highway import register_envs  # noqa: E402

__version__ = "0.1.0"

register_envs()
# Each host's checks of a scenario, imported when a scenario of its backend is validated.
hosts.register("sumo", "postcrash.sumo.config:RULES")
hosts.register("highway", "postcrash.highway.checks:RULES")
