"""The pybullet test stand: the leg on its vertical rail (the only place pybullet is imported).

* the URDF it loads is :mod:`qddleg_core.robot_description` (pybullet-free: the bridges
  publish it on ``robot_description``, the live view draws it).
* :mod:`qddleg_core.simulation.stand` -- :class:`SimulatedStand`, torque-controlled physics.
* :mod:`qddleg_core.simulation.pybullet_backend` -- the bridge's ``pybullet`` LegBackend.

Importing this package does not import pybullet; :mod:`stand` does.
"""
