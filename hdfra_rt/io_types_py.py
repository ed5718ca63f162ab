"""Python mirror of the constants in io_types.pxd (a test keeps them equal)."""
FRESH_ENCODERS = 1
FRESH_PRESSURES = 2
FRESH_STRAINS = 4
FRESH_VALVE_STATUS = 8
N_JOINTS = 3
N_MODES = 2
FRESH_ENC_J1 = 0x100          # per-frame bits: << joint index for J2, J3
FRESH_PRES_J1 = 0x800
FRESH_STRAIN_L3 = 0x4000
FRESH_VALVE_J1 = 0x8000
