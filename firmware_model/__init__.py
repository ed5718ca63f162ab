"""Behavioural models of the field devices' firmware (valve amplifiers, encoders,
pressure transducers, the strain-gauge node): CANopen state machines, watchdogs,
quantisation and sampling on SYNC. Knows nothing of the controller's internals."""
