"""The formation runtime: every formation of a run in SUMO, driven by one step listener.

- :mod:`.runtime`: :class:`~.runtime.FormationListener` (the ``traci.StepListener``),
  :func:`~.runtime.attach` and the choice of the formations' source;
- :mod:`.placed`: one formation placed on its route (the paper's scenario);
- :mod:`.demand`: formations in the demand, entering and leaving over time, with
  :mod:`.plan` (when and where they enter, their books' fields and the constants),
  :mod:`.references` (their compiled references), :mod:`.governor` (speed governing and
  hold-back) and :mod:`.books` (their tables);
- :mod:`.frame`: the road frame's per-step maps both sources use.
"""
