"""Scenario files (DESIGN §5): TOML, strict, every key overridable with ``--set``.

One module a group of sections, the scenario that holds them, and the loader:

- ``body``: ``[vehicle]``, ``[model]``;  ``controller``: ``[control]``;
  ``collision``: ``[collision]``, ``[collision.striker]``;  ``aftermath``: ``[contacts]``,
  ``[metrics]``;  ``sumo``, ``highway``: each host's own section;
- ``core``: ``Scenario``, the checks across sections;  ``loading``: TOML, ``--set``, errors.

The sub-step rule is ``postcrash.stepping``'s. A host's own checks are in its package,
registered with ``postcrash.hosts``: nothing here imports a host.
"""

from postcrash.scenario.aftermath import ContactsSection, MetricsSection
from postcrash.scenario.base import SPEED_LIMIT_MPS, YAW_RATE_LIMIT_RAD_S
from postcrash.scenario.body import ModelSection, VehicleSection
from postcrash.scenario.collision import CollisionSection, StrikerSection
from postcrash.scenario.controller import TUNE_START, ControlSection
from postcrash.scenario.core import Scenario, model_impact
from postcrash.scenario.highway import HIGHWAY_ENV_KEYS, HighwaySection
from postcrash.scenario.loading import (
    apply_sets,
    from_keywords,
    load_scenario,
    parse_set,
    read_toml,
    validate,
)
from postcrash.scenario.sumo import SumoSection
from postcrash.stepping import (
    DEFAULT_SUBSTEP_S,
    MAX_SUBSTEPS,
    MIN_DEFAULT_SUBSTEP_S,
    SUBSTEPS_A_SECOND,
    fitting_substep,
)

__all__ = [
    "DEFAULT_SUBSTEP_S", "HIGHWAY_ENV_KEYS", "MAX_SUBSTEPS", "MIN_DEFAULT_SUBSTEP_S",
    "SPEED_LIMIT_MPS", "SUBSTEPS_A_SECOND", "TUNE_START", "YAW_RATE_LIMIT_RAD_S",
    "CollisionSection", "ContactsSection", "ControlSection", "HighwaySection", "MetricsSection",
    "ModelSection", "Scenario", "StrikerSection", "SumoSection", "VehicleSection", "apply_sets",
    "fitting_substep", "from_keywords", "load_scenario", "model_impact", "parse_set",
    "read_toml", "validate",
]
