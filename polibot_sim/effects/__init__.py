"""The effects catalog: physical and measurement effects the nominal model may lack.

Each effect is a small unit with a name, its physical meaning, parameters
(units, bounds, an "off" value) and the way it changes the model: the
config or the terrain before the build, forces or belt speeds each control
period (physical effects, applied by :class:`polibot_sim.physics.core.Twin`),
or what the sensors read (measurement effects, applied by
:func:`apply_measurement`).  Third-party effects plug in through the Python
entry-point group ``polibot_sim.effects`` (each entry point is an Effect
subclass).
"""
from .catalog import (CATALOG, Effect, Param, apply_measurement, catalog, effect_from_dict, make_effect,
                      changes_run, simulated_effects)

__all__ = ["CATALOG", "Effect", "Param", "apply_measurement", "catalog", "effect_from_dict", "make_effect",
           "changes_run", "simulated_effects"]
