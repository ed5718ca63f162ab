"""Behavioural models of the field devices' firmware (valve amplifiers, encoders,
pressure transducers, the strain-gauge node): CANopen state machines, watchdogs,
quantisation and sampling on SYNC. Knows nothing of the controller's internals.

One module per device type, each a pure model (state + update from inputs and node time
to outputs) plus a thin adapter to the DBC frames (a ``canopen.CanopenNode``):

- ``canopen``  -- NMT slave, heartbeat producer/consumer, EMCY, the adapter base
- ``valve``    -- CiA 408-style amplifier: device state machine, setpoint watchdog,
  current limit and first-order current loop (``ValveAmplifier``, ``ValveNode``)
- ``encoder``  -- CiA 406-style joint encoder (``JointEncoder``, ``EncoderNode``)
- ``pressure`` -- pressure transducers A/B (``PressureTransducer``, ``PressureNode``)
- ``strain``   -- link-3 strain gauges and the strain-to-modal reconstruction
  (``StrainGauges``, ``StrainNode``, ``gauge_matrix``, ``reconstruction_matrix``)
- ``signals``  -- DBC value tables and quantisation, seeded noise

``hil.rig.devices.DeviceSet`` puts the ten nodes on the bus schedule; docs/hil.md describes
the state machines, the timing and the boot sequence.
"""
