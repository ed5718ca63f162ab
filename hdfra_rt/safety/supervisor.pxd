# The safety supervisor's C contract: inputs, parameters, state and event structs, and the
# compiled Supervisor. cimport from a compiled worker:
#     from hdfra_rt.safety.supervisor cimport Supervisor, SAFETY_TRIPPED
# Per substep (after the controller step, before encoding the setpoints):
#     sup.inp.t_s = t; sup.inp.substep = k; sup.inp.fresh_mask = meas.fresh_mask
#     sup.inp.ctrl_status = status
#     sup.set_demand(xd, xd_dot, t_xd)      # the controller's position demand (following error)
#     if sup.check(&meas, &cmd) == SAFETY_TRIPPED: sup.safe_command(&cmd)
# With a ControllerCodec attached, check() gathers node health and rejection counters
# from it (gather()); without one, fill inp's counters yourself.
from libc.stdint cimport uint8_t, uint16_t, uint32_t, uint64_t, int32_t, int64_t
from hdfra_rt.io_types cimport Measurement, Command
from hdfra_rt.can.codec cimport Codec, NodeHealth

cdef enum:
    SAFETY_N_MON = 10          # monitored cyclic inputs: EncoderJ1..3, PressureJ1..3, StrainL3, ValveStatusJ1..3
    SAFETY_MAX_NODES = 16      # device nodes with a heartbeat / EMCY (10 in the DBC)
    SAFETY_EVENT_CAP = 256     # event ring (oldest overwritten, counted as dropped)
    SAFETY_WIN = 16            # error-time rings (e2e, bus errors)
    SAFETY_N_CAUSES = 22

cpdef enum SafetyStateCode:
    SAFETY_INACTIVE = 0        # not armed yet: inputs tracked, nothing trips
    SAFETY_ARMED = 1           # monitoring: the first cause trips
    SAFETY_TRIPPED = 2         # safe state held until rearm()

cpdef enum SafetyCause:
    CAUSE_NONE = 0
    CAUSE_TIMEOUT = 1          # cyclic input frame missing longer than its timeout
    CAUSE_HEARTBEAT = 2        # heartbeat consumer timeout
    CAUSE_NODE_STATE = 3       # a node's heartbeat reports a state other than OPERATIONAL
    CAUSE_VALVE_FAULT = 4      # status word FAULT_HOLD / FAULT_DISABLED
    CAUSE_VALVE_STATE = 5      # armed, valve not DEVICE_MODE_ACTIVE (after the grace time)
    CAUSE_EMCY = 6             # an EMCY with error code != 0
    CAUSE_ESTOP = 7            # EStop frame Active received
    CAUSE_SENSOR_STATUS = 8    # encoder ALARM, pressure/strain FAULT or OVER_RANGE
    CAUSE_POSITION_LIMIT = 9
    CAUSE_VELOCITY_LIMIT = 10
    CAUSE_PRESSURE_LIMIT = 11
    CAUSE_NONFINITE_INPUT = 12
    CAUSE_NONFINITE_OUTPUT = 13
    CAUSE_SATURATION = 14      # controller output saturated longer than saturation_max_s
    CAUSE_E2E_ERRORS = 15      # CRC / counter / DLC / range rejections above the threshold
    CAUSE_LATE_FRAME = 16      # TPDO outside the synchronous window
    CAUSE_BUS_ERRORS = 17      # error frames above the threshold, bus-off, error passive
    CAUSE_SENSOR_STUCK = 18    # reading frozen after it was moving
    CAUSE_EXTERNAL = 19        # trip() called by the application
    CAUSE_NOT_SEEN = 20        # (arm refusal only) an input or heartbeat never received
    CAUSE_FOLLOWING_ERROR = 21 # |demand - position| beyond the window for longer than its time (CiA 402 0x6065/0x6066)

cpdef enum SafetyEventKind:
    EV_TRIP = 1                # the first cause: entered the safe state
    EV_CAUSE = 2               # a further cause while tripped (first occurrence of each)
    EV_WARNING = 3             # below the trip threshold (single E2E error, ...)
    EV_ARM = 4
    EV_REARM = 5
    EV_REFUSED = 6             # arm/rearm refused (code = bit mask of persisting causes)
    EV_LOSSY_ON = 7            # other inputs show losses: lossy timeouts in force
    EV_LOSSY_OFF = 8

cdef struct SafetyIn:
    double t_s                         # time of this substep's SYNC
    int64_t substep                    # schedule substep index of that SYNC (counter - 1)
    uint32_t fresh_mask                # Measurement.fresh_mask of this substep (codec bits)
    int32_t ctrl_status                # controller status bits (CTRL_*)
    uint8_t encoder_status[3]          # held sensor status nibbles
    uint8_t pressure_status[3]
    uint8_t strain_status
    uint64_t rx_errors                 # cumulative integrity rejections, all messages
    uint64_t rx_bad[SAFETY_N_MON]      # cumulative rejections per monitored input
    uint32_t hb_count[SAFETY_MAX_NODES]    # cumulative heartbeats per device node
    uint8_t nmt_state[SAFETY_MAX_NODES]    # last heartbeat state (0xFF: none)
    uint32_t emcy_count[SAFETY_MAX_NODES]  # cumulative EMCYs per device node
    uint16_t emcy_code[SAFETY_MAX_NODES]   # last EMCY error code
    uint64_t bus_error_frames          # cumulative (CanBus.stats.rx_error_frames)
    uint64_t bus_off
    uint64_t error_passive
    uint8_t demand_valid               # 1: demand_* hold the controller's position demand
    double demand_rad[3]               # position demand (the controller's TD output) at demand_t_s
    double demand_rate_rad_s[3]        # its rate, to refer it to an encoder's sample time
    double demand_t_s
    int32_t sync_late_substeps         # this substep sent the SYNCs of skipped substeps, the oldest
                                       # this many substeps late: answers that late are on time

cdef struct SafetyParams:
    double timeout_s[SAFETY_N_MON]
    double timeout_lossy_s[SAFETY_N_MON]
    double period_s[SAFETY_N_MON]
    int32_t period_k[SAFETY_N_MON]
    int32_t phase_k[SAFETY_N_MON]
    uint32_t fresh_bit[SAFETY_N_MON]
    int32_t stuck_n[SAFETY_N_MON]
    double stuck_act[SAFETY_N_MON]
    int32_t sync_window
    int32_t late_max                   # late frames of one input within late_window_s that trip
    double late_window_s
    double hb_timeout_s
    double hb_timeout_lossy_s
    double loss_tau_s
    double corroboration
    double pos_min[3]
    double pos_max[3]
    double vel_max[3]
    double p_max
    double p_min
    double p_min_persist_s
    double i_limit
    double sat_max_s
    int32_t e2e_max
    double e2e_window_s
    int32_t buserr_max
    double buserr_window_s
    uint8_t require_active
    double grace_s
    uint8_t fe_enabled
    double fe_window[3]                # following error window (rad), per joint
    double fe_time[3]                  # following error time (s), per joint
    double substep_s
    int32_t n_nodes
    uint16_t sw_active
    uint16_t sw_fault_hold
    uint16_t sw_fault_disabled
    uint8_t nmt_operational
    uint8_t enc_alarm
    uint8_t sensor_fault
    uint8_t sensor_over_range

cdef struct SafetyEvent:
    double t_s
    int32_t kind                       # SafetyEventKind
    int32_t cause                      # SafetyCause
    int32_t index                      # input / node / joint / chamber index, -1: none
    int32_t code                       # EMCY code, status word, NMT state, reason, ...
    double value                       # the offending value
    double limit                       # the limit it violated

cdef struct SafetyState:
    int32_t state
    uint8_t started
    double t_prev
    double t_arm
    double last_t[SAFETY_N_MON]
    uint8_t seen[SAFETY_N_MON]
    double miss[SAFETY_N_MON]
    uint8_t lossy
    double val[SAFETY_N_MON][2]
    int32_t same[SAFETY_N_MON][2]
    double act[SAFETY_N_MON][2]
    uint8_t have_val[SAFETY_N_MON]
    double enc_q[3]
    double enc_t[3]
    uint8_t enc_have[3]
    double low_since[6]
    double sat_since
    double fe_since[3]                 # first sample of the current excursion beyond the window (-1: inside)
    double fe_peak[3]                  # largest |following error| while armed
    double fe_over_max[3]              # longest excursion beyond the window while armed (s)
    double fe_last[3]                  # the latest following error (rad)
    double hb_last_t[SAFETY_MAX_NODES]
    uint8_t hb_seen[SAFETY_MAX_NODES]
    uint32_t hb_prev[SAFETY_MAX_NODES]
    uint32_t emcy_prev[SAFETY_MAX_NODES]
    uint64_t rx_errors_prev
    uint64_t rx_bad_prev[SAFETY_N_MON]
    double late_t[SAFETY_N_MON][SAFETY_WIN]    # each input's late-frame times (a ring)
    int32_t late_n[SAFETY_N_MON]
    double e2e_t[SAFETY_WIN]
    int32_t e2e_n
    uint64_t buserr_prev
    uint64_t busoff_prev
    uint64_t passive_prev
    double buserr_t[SAFETY_WIN]
    int32_t buserr_n
    uint8_t estop_active
    uint8_t estop_reason
    double recent_t[SAFETY_N_CAUSES]
    uint32_t block_mask                # conditions that block arm/rearm, from the latest check
    uint32_t logged_mask
    int32_t first_cause
    int32_t first_index
    int32_t first_code
    double first_t
    double first_value
    double first_limit
    uint64_t checks
    uint64_t trips
    uint32_t warnings[SAFETY_N_CAUSES]  # below-threshold occurrences per cause (EV_WARNING)

cdef class Supervisor:
    cdef SafetyParams p
    cdef SafetyState s
    cdef public object config
    cdef readonly object db
    cdef readonly object profile
    cdef readonly tuple node_names
    cdef readonly tuple input_names
    cdef SafetyEvent ring[SAFETY_EVENT_CAP]
    cdef uint64_t n_events
    cdef uint32_t last_refused
    cdef SafetyIn inp
    # attached codec (optional): pointers into its C state, the object kept alive
    cdef object codec
    cdef const NodeHealth* h
    cdef const uint64_t* c_counts
    cdef const uint64_t* c_by_msg
    cdef int32_t c_msg[SAFETY_N_MON]
    cdef int32_t c_node[SAFETY_MAX_NODES]
    cdef Codec estop_codec
    cdef uint32_t estop_id
    cdef uint16_t cw_disabled
    cdef object _cw
    cdef object _estop_reasons
    cdef object _nmt_commands
    cdef object _command_frames       # [(message, data signal names, cw index or -1 per valve...)]
    cdef object _ext_reason

    cdef void gather(self) noexcept nogil
    cdef int check(self, const Measurement* meas, const Command* cmd) noexcept nogil
    cdef void safe_command(self, Command* cmd) noexcept nogil
    cdef void set_demand(self, const double* pos_rad, const double* rate_rad_s, double t_s) noexcept nogil
    cdef void _following_error(self, int j, double t_sample, double x) noexcept nogil
    cdef int on_frame(self, uint32_t frame_id, const uint8_t* data, int dlc, double t_s) noexcept nogil
    cdef void on_estop(self, int active, int reason, double t_s) noexcept nogil
    cdef void trip_c(self, int cause, int index, int code, double value, double limit, double t_s) noexcept nogil
    cdef void _warn(self, int cause, int index, int code, double value, double limit) noexcept nogil
    cdef void _cause(self, int cause, int index, int code, double value, double limit) noexcept nogil
    cdef void _event(self, int kind, int cause, int index, int code, double value, double limit, double t_s) noexcept nogil
    cdef uint32_t _persisting(self, double t) noexcept nogil
