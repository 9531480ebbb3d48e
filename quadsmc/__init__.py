"""quadsmc: Monte-Carlo robustness studies of a quadrotor's DO-based
nonsingular terminal sliding-mode controller (Ahmed & Chen 2018).

The public API, re-exported explicitly::

    import quadsmc
    traj = quadsmc.simulate({"dist.roll.amplitude": 2.0})
    table = quadsmc.make_table(100, {"gain.roll.L": np.linspace(0.5, 5, 100)})
    res = quadsmc.run_table(table)
    df = quadsmc.run(pd.DataFrame({"gain.*.L": [1.0, 2.0, 4.0]}))   # parameters in, results out
    quadsmc.summarize(df); quadsmc.plot(df); quadsmc.save(df, "r.parquet")   # or a result file
"""
from typing import TYPE_CHECKING

from quadsmc import settings as _settings
from quadsmc._version import __version__

_settings.check()   # QUADSMC_* and NUMBA_* values: one line, before numba reads them

#: public name -> the module that defines it; imported on first use (PEP 562),
#: so that ``import quadsmc`` (and ``quadsweep --help``) costs no numba,
#: pandas or pyarrow import
_EXPORTS = {
    "ParameterError": "quadsmc.errors", "QuadsmcError": "quadsmc.errors",
    "UserError": "quadsmc.errors",
    "PARAM_NAMES": "quadsmc.scenario.specs", "SPECS": "quadsmc.scenario.specs",
    "Scenario": "quadsmc.scenario.params", "make_table": "quadsmc.scenario.params",
    "RunResult": "quadsmc.engine.runner", "Status": "quadsmc.engine.runner",
    "Trajectory": "quadsmc.engine.runner", "run_table": "quadsmc.engine.runner",
    "simulate": "quadsmc.engine.runner",
    "sweep": "quadsmc.study.sweep", "run": "quadsmc.study.frames",
    "units": "quadsmc.results.files",
    "summarize": "quadsmc.results.analysis", "save": "quadsmc.results.analysis",
    "Summary": "quadsmc.results.analysis", "to_xarray": "quadsmc.results.analysis",
    "plot": "quadsmc.figures.analysis", "report": "quadsmc.figures.report",
    "Figures": "quadsmc.figures.plots",
}

__all__ = [
    "__version__", "ParameterError", "QuadsmcError", "UserError", "PARAM_NAMES", "SPECS",
    "Scenario", "make_table", "RunResult", "Status", "Trajectory", "run_table", "simulate",
    "sweep", "run", "units", "summarize", "Summary", "save", "plot", "report", "Figures",
    "to_xarray",
]


def __getattr__(name: str):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'quadsmc' has no attribute {name!r}")
    import importlib
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value     # once: later lookups do not come here
    return value


def __dir__():
    return sorted(set(globals()) | set(_EXPORTS))


if TYPE_CHECKING:
    from quadsmc.engine.runner import RunResult, Status, Trajectory, run_table, simulate
    from quadsmc.errors import ParameterError, QuadsmcError, UserError
    from quadsmc.figures.analysis import plot
    from quadsmc.figures.plots import Figures
    from quadsmc.figures.report import report
    from quadsmc.results.analysis import Summary, save, summarize, to_xarray
    from quadsmc.results.files import units
    from quadsmc.scenario.params import Scenario, make_table
    from quadsmc.scenario.specs import PARAM_NAMES, SPECS
    from quadsmc.study.frames import run
    from quadsmc.study.sweep import sweep
