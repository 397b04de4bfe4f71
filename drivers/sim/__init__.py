"""Simulated CiA 402 cable drives with the joint as their load (issue 3).

- :mod:`drivers.sim.plant`   pure plant: motors (2nd-order CSP response, torque limit,
  friction), elastic cables, the joint's equilibrium pose and tensions, snap/spike/stall.
- :mod:`drivers.sim.slave`   one CANopen CiA 402 slave (NMT, SDO, PDO, heartbeats, EMCY).
- :mod:`drivers.sim.faults`  run-time fault switches and their command language.
- :mod:`drivers.sim.network` four slaves + one plant on one bus: stepped ``poll(now_s)`` or
  its own thread.
- :mod:`drivers.sim.cli`     the process ``cdps-drive-sim`` / ``python -m drivers.sim``.
- cost figures of the simulated plant: ``tools/bench_plant`` (tools/bench_sim.py).
"""
