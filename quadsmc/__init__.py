"""quadsmc: Monte-Carlo robustness studies of a quadrotor's DO-based
nonsingular terminal sliding-mode controller (Ahmed & Chen 2018).

The public API, re-exported explicitly::

    import quadsmc
    traj = quadsmc.simulate({"dist.roll.amplitude": 2.0})
    table = quadsmc.make_table(100, {"gain.roll.L": np.linspace(0.5, 5, 100)})
    res = quadsmc.run_table(table)
    df = quadsmc.run(pd.DataFrame({"gain.*.L": [1.0, 2.0, 4.0]}))   # parameters in, results out
"""
import os as _os

import quadsmc.settings as _env
from quadsmc._version import __version__

_env.check()            # QUADSMC_* and NUMBA_* values: one line, before numba reads them

from quadsmc.engine.cpu import prefer_wide_vectors as _prefer_wide_vectors  # noqa: E402

_prefer_wide_vectors()  # before numba is imported: 512-bit vectors where the CPU has them
_env.import_numba()     # a NUMBA_* value numba cannot parse: one line, not a warning

from quadsmc.engine.cache import drop_stale_kernel_cache as _drop_stale_kernel_cache  # noqa: E402

if _os.environ.get("QUADSMC_NO_JIT", "") in ("", "0"):
    _drop_stale_kernel_cache()

from quadsmc.engine.threads import install as _install_threads  # noqa: E402

_install_threads()   # the sweep driver's worker threads (the core imports no threading)

from quadsmc.engine.runner import RunResult, Status, Trajectory, run_table, simulate
from quadsmc.errors import ParameterError, QuadsmcError, UserError
from quadsmc.results.files import units
from quadsmc.scenario.params import PARAM_NAMES, SPECS, Scenario, make_table
from quadsmc.study.frames import run
from quadsmc.study.sweep import sweep

__all__ = [
    "__version__", "ParameterError", "QuadsmcError", "UserError", "PARAM_NAMES", "SPECS",
    "Scenario", "make_table", "RunResult", "Status", "Trajectory", "run_table", "simulate",
    "sweep", "run", "units",
]
