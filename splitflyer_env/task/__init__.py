"""The module task: what one SplitFlyer module is asked to do, written once for every env.

Rows are (world x module): ``SplitFlyer/Bicopter-v0`` and ``Quadcopter-v0`` are one body per
world, ``splitflyer_v0`` two module agents per robot, docked or split; both shells call the same
pieces:

* :mod:`.config` -- the argument table and :class:`~.config.ModuleTaskConfig`, the fields every
  env shares (:func:`~.config.parse_module_task`), the domain-randomisation ranges;
* :mod:`.episode` -- start states and domain-randomisation draws (and the code that applies a draw);
* :mod:`.options` -- the reset-options rule and the start-pose checks;
* :mod:`.terms` -- the reward terms and termination flags (one compiled row function);
* :mod:`.observation` -- the observation layout (:class:`~.observation.ObsLayout`) and its
  compiled builder: a split module of ``splitflyer_v0`` starts with the ``Bicopter-v0`` observation;
* :mod:`.weather` -- wind, gusts and the lab air-flow disturbance, one object.
"""
