"""The virtual bike: the ridden truth, synthetic sensors, sessions.

The bike it rides has the hidden effects of :mod:`motorace.model.effects` (THE catalogue,
``EFFECTS``, and :func:`~motorace.model.effects.apply_effects`, which turns a nominal vehicle
into the "real" bike, :class:`~motorace.model.effects.RealBike`); they live in the model so
that ``motorace diagnose`` can name them back without importing the generator.

- :mod:`motorace.synth.trajectory` — the continuous truth (pose, rates, specific force,
  pack and motor states) of a simulated run, evaluated at any time.
- :mod:`motorace.synth.sensors` — sensor streams with noise, bias, drift, latency, dropouts.
- :mod:`motorace.synth.session` — multi-lap rides with rider variation, bag and truth output.
- :mod:`motorace.synth.live` — the same ride advanced live, obeying a torque limit.
- :mod:`motorace.synth.hidden` — logs with hidden effects decoded by the diagnosis' reader,
  for the diagnosis tests and bench.
"""

__all__: list[str] = []
