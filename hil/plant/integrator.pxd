# Compiled plant: the 5-DOF rigid-flexible arm + three hydraulic actuators.
# State layout (NY = 19): q[0:5] = g1 g2 g3 p1 p2, qd[5:10], spool xv[10:13] (m),
# chamber A pressure pa[13:16] (Pa), chamber B pressure pb[16:19] (Pa).

cdef enum:
    NQ = 5
    NY = 19
    NJ = 3
    IY_QD = 5
    IY_XV = 10
    IY_PA = 13
    IY_PB = 16
    N_ARM = 24
    N_HYD = 14
    N_ACT = 9

# hydraulic vector layout (PlantParams.hydraulic_vector)
cdef enum:
    H_PS = 0
    H_PT = 1
    H_BETA = 2
    H_RHO = 3
    H_CD = 4
    H_W = 5
    H_GE = 6
    H_XMAX = 7
    H_UNDERLAP = 8
    H_TAUV = 9
    H_PLAM = 10
    H_LEAK = 11
    H_PMIN = 12
    H_PRELIEF = 13

# actuator table columns (PlantParams.actuator_table)
cdef enum:
    A_KIND = 0      # 0 motor, 1 cylinder
    A_BASE = 1
    A_ROD = 2
    A_CHI0 = 3
    A_AREA_A = 4    # cap area, or motor displacement
    A_AREA_B = 5    # annulus area, or motor displacement
    A_STROKE = 6
    A_VOL0 = 7      # dead volume (cylinder) or port volume (motor)
    A_FRIC = 8

cdef struct PlantModel:
    double arm[24]
    double hyd[14]
    double act[3][9]
    double modal_c[2]
    int actuators_on          # 0: actuators removed (energy tests): no torque, no friction
    double d_acc[3]           # injected joint acceleration disturbance (rad/s^2), ZOH
    double d_torque_rate[3]   # injected hydraulic torque-rate disturbance (N m/s), ZOH

cdef struct ActuatorOut:
    double torque[3]          # hydraulic torque on each joint (N m), friction excluded
    double moment_arm[3]      # d(length)/d(gamma) (m/rad; 1 for the motor)
    double piston[3]          # piston position from the retracted stop (m; motor: 0)

cdef void plant_derivative(const PlantModel* m, const double* y, const double* i_cmd,
                           double* ydot, ActuatorOut* out) noexcept nogil
cdef void plant_rk4(const PlantModel* m, double* y, const double* i_cmd, double h, int n) noexcept nogil


cdef class CompiledPlant:
    # declared here so that a compiled closed loop (hil/transports/direct_loop.pyx) can
    # step the same model and state without a Python call per substep
    cdef PlantModel model
    cdef double y[19]
    cdef double i_hold[3]
    cdef public double t
    cdef readonly double h
