"""swarmftc: decentralized fault-tolerant control of multi-robot teams.

Every robot runs a local observer of the whole team fed by its neighbours' messages, a
centroid + formation controller, residuals with adaptive thresholds that detect and
isolate a fault on any teammate, and a reconfiguration that excludes the faulty robot.

    >>> import swarmftc
    >>> result = swarmftc.simulate(swarmftc.load_scenario("scenarios/paper.toml"))
    >>> result.summary()["exclusions"]

The names below ``simulate`` are imported on first use (:mod:`swarmftc.lazy`).
"""

from typing import TYPE_CHECKING

from .design import RosterPlan, TeamDesign
from .errors import DesignError, MissingExtra, ScenarioError, SwarmFTCError
from .lazy import lazy_names
from .scenario import Scenario, load_scenario, scenario_from_dict
from .sim.result import Result
from .simulate import BACKENDS, simulate  # (eager: ``swarmftc.simulate`` is also a module)
from .topology import Topology

if TYPE_CHECKING:
    from . import analysis, plants
    from .analysis.calibration import calibrate
    from .outputs import write_outputs
    from .robot import EstimateMessage, NodeStep, RobotNode
    from .sim.batch import Trial, simulate_batch

__version__ = "0.1.0"

__getattr__, __dir__ = lazy_names(__name__, globals(), {
    "analysis": ".analysis:", "plants": ".plants:", "calibrate": ".analysis.calibration",
    "write_outputs": ".outputs", "EstimateMessage": ".robot", "NodeStep": ".robot",
    "RobotNode": ".robot", "Trial": ".sim.batch", "simulate_batch": ".sim.batch"})


def write_report(out_dir, path=None):
    """``OUT_DIR/report.html`` of a run's or a sweep's output directory
    (:func:`swarmftc.report.write_report`; the ``report`` extra)."""
    from .report import write_report as write

    return write(out_dir, path)

__all__ = [
    "BACKENDS",
    "DesignError",
    "EstimateMessage",
    "MissingExtra",
    "NodeStep",
    "Result",
    "RobotNode",
    "RosterPlan",
    "Scenario",
    "ScenarioError",
    "SwarmFTCError",
    "TeamDesign",
    "Topology",
    "Trial",
    "__version__",
    "analysis",
    "calibrate",
    "load_scenario",
    "plants",
    "scenario_from_dict",
    "simulate",
    "simulate_batch",
    "write_outputs",
    "write_report",
]
