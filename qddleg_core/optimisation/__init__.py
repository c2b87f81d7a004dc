"""Trajectory optimisation (the only place in qddleg_core that imports CasADi).

* :mod:`qddleg_core.optimisation.knee_extensor` -- the knee-extensor jump NLP of thesis
  section 2.1.3, built once with CasADi/IPOPT and solved many times.
* :mod:`qddleg_core.optimisation.slsqp_reference` -- the same formulation with scipy's SLSQP,
  a second implementation for tests and benchmarks.
* :mod:`qddleg_core.optimisation._plan` -- ``plan_from_solution``: the decision vector and
  model outputs -> :class:`~qddleg_core.plan.JumpPlan` step the optimisers share.
* :mod:`qddleg_core.optimisation._warm_start` -- the warm-start policy the CasADi optimisers
  share (successes at nearby limits only; suspicious warm results checked cold).

Importing this package does not import CasADi; the submodules do.
"""
