# The contract between the codec, the controller and the safety chain.
# Plain C structs (no Python objects) so the whole cycle can run without the GIL.
# Units are in the field names. Joint order: J1 (yaw, motor), J2, J3 (cylinders).
from libc.stdint cimport uint8_t, uint16_t, uint32_t, int64_t

cdef enum:
    N_JOINTS = 3
    N_MODES = 2
    N_GAUGES = 2

# validity bits in Measurement.fresh_mask: set by the codec when a frame carrying the
# quantity was accepted in the current substep (cleared by the loop at substep start)
cdef enum FreshBit:
    FRESH_ENCODERS = 1
    FRESH_PRESSURES = 2
    FRESH_STRAINS = 4
    FRESH_VALVE_STATUS = 8

# per-frame bits: the frame of one joint's device arrived in this substep (the codec sets
# them; a group bit above is set once all frames of its group have arrived)
cdef enum FreshFrameBit:
    FRESH_ENC_J1 = 0x100
    FRESH_ENC_J2 = 0x200
    FRESH_ENC_J3 = 0x400
    FRESH_PRES_J1 = 0x800
    FRESH_PRES_J2 = 0x1000
    FRESH_PRES_J3 = 0x2000
    FRESH_STRAIN_L3 = 0x4000
    FRESH_VALVE_J1 = 0x8000
    FRESH_VALVE_J2 = 0x10000
    FRESH_VALVE_J3 = 0x20000

cdef struct Measurement:
    double t_s                              # time of the SYNC the samples belong to
    double joint_pos_rad[3]
    double joint_vel_rad_s[3]               # encoder speed (may be unavailable: NaN)
    double p_a_pa[3]                        # chamber A / motor port A pressure
    double p_b_pa[3]                        # chamber B / motor port B pressure
    double strain[2]                        # bending strain at the two gauges (1)
    double valve_current_a[3]               # amplifier-reported actual current
    double spool_pos_frac[3]                # spool position, fraction of full stroke
    uint16_t valve_status[3]                # CiA 408 status word
    uint32_t fresh_mask
    double sample_late_s                    # how far behind its substep's grid time this substep's
                                            # SYNC went out (the devices sample on its arrival); 0: on time

cdef struct Command:
    double valve_current_a[3]               # setpoint to the valve amplifiers
    uint16_t control_word[3]                # CiA 408 control word
