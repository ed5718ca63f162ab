# The compiled CAN codec: C structs precomputed from the DBC (via cantools) at
# construction, and noexcept nogil encode/decode over them. cimport this from the loop:
#     from hdfra_rt.can.codec cimport ControllerCodec, RX_OK
from libc.stdint cimport uint8_t, uint16_t, uint32_t, uint64_t, int8_t, int16_t, int64_t
from hdfra_rt.io_types cimport Measurement, Command

cdef enum:
    CODEC_MAX_SIGNALS = 12
    CODEC_MAX_MESSAGES = 96
    CODEC_MAX_TX = 8            # controller frames built from a Command (setpoints, control words)
    CODEC_MAX_NODES = 16
    CODEC_N_IDS = 2048          # classic CAN 11-bit identifiers
    CODEC_MAX_DLC = 8
    N_STATUS = 7

# Result of every encode/decode. 0 = accepted; the others are rejection reasons
# (counted per receiver, per message). Never an exception under nogil.
cpdef enum RxStatus:
    RX_OK = 0
    RX_UNKNOWN_ID = 1
    RX_WRONG_DLC = 2
    RX_BAD_CRC = 3
    RX_REPEATED_COUNTER = 4
    RX_COUNTER_JUMP = 5
    RX_OUT_OF_RANGE = 6

cdef enum SigRole:
    ROLE_DATA = 0
    ROLE_COUNTER = 1
    ROLE_CRC = 2

# Per-frame freshness bits (FRESH_ENC_J1 ...) live with the Measurement struct in
# io_types.pxd: the controller reads them too.
from hdfra_rt.io_types cimport (FRESH_ENC_J1, FRESH_ENC_J2, FRESH_ENC_J3, FRESH_PRES_J1, FRESH_PRES_J2,
                                FRESH_PRES_J3, FRESH_STRAIN_L3, FRESH_VALVE_J1, FRESH_VALVE_J2,
                                FRESH_VALVE_J3)

cdef struct SigLayout:
    uint8_t shift           # bit shift in the 64-bit frame word (LE word or BE word)
    uint8_t length          # bits
    uint8_t big_endian      # 1: Motorola (BE word), 0: Intel (LE word)
    uint8_t is_signed
    uint8_t role            # SigRole
    int8_t data_index       # slot in the physical-values array; -1 for E2E signals
    uint64_t mask
    uint64_t sign_bit
    double scale
    double offset
    double enc_min          # DBC minimum - |scale|*1e-6 (cantools' strict encode rule)
    double enc_max
    double bits_lo          # representable raw range of the bit field
    double bits_hi
    int64_t raw_lo          # accepted raw range on decode (DBC min/max in raw units)
    int64_t raw_hi

cdef struct MsgLayout:
    uint32_t frame_id
    uint8_t dlc
    uint8_t n_signals
    uint8_t n_data
    int8_t crc_byte         # -1: no CRC
    int8_t counter_sig      # index into sig[], -1: no alive counter
    uint8_t counter_mask    # 2^bits - 1 of the alive counter
    uint8_t any_big_endian
    uint8_t data_id_lo      # E2E data ID = frame id, low byte then high byte
    uint8_t data_id_hi
    SigLayout sig[CODEC_MAX_SIGNALS]

cdef struct RxState:
    int16_t last_counter    # -1: nothing received yet (first frame accepted)
    uint8_t max_delta       # largest accepted counter step (1 = no loss tolerated)

# Health as seen by the controller's receiver (heartbeats, EMCY, sensor status nibbles)
cdef struct NodeHealth:
    uint8_t nmt_state[CODEC_MAX_NODES]        # last heartbeat state (0xFF: none yet)
    uint32_t heartbeats[CODEC_MAX_NODES]      # accepted heartbeats per node
    uint16_t emcy_code[CODEC_MAX_NODES]       # last EMCY error code (0 = reset)
    uint8_t emcy_register[CODEC_MAX_NODES]
    uint32_t emcy_count[CODEC_MAX_NODES]
    uint8_t encoder_status[3]
    uint8_t pressure_status[3]
    uint8_t strain_status

cdef uint8_t crc8_e2e(uint8_t id_lo, uint8_t id_hi, const uint8_t* data, int n, int skip) noexcept nogil
cdef int msg_decode(const MsgLayout* m, const uint8_t* data, int dlc, double* values,
                    RxState* st, int* counter_out) noexcept nogil
cdef int msg_encode(const MsgLayout* m, const double* values, uint8_t counter,
                    uint8_t* out) noexcept nogil

cdef class Codec:
    cdef MsgLayout msgs[CODEC_MAX_MESSAGES]
    cdef int16_t index_of[CODEC_N_IDS]
    cdef uint8_t rx_enabled[CODEC_MAX_MESSAGES]
    cdef uint8_t tx_enabled[CODEC_MAX_MESSAGES]
    cdef RxState rx_state[CODEC_MAX_MESSAGES]
    cdef uint8_t tx_counter[CODEC_MAX_MESSAGES]
    cdef uint64_t counts[N_STATUS]                          # [0] accepted, [k] reason k
    cdef uint64_t counts_by_msg[CODEC_MAX_MESSAGES][N_STATUS]
    cdef uint64_t unknown_last_id
    cdef int n_msgs
    cdef readonly object db
    cdef readonly object node
    cdef readonly tuple names
    cdef readonly tuple data_signal_names
    cdef readonly tuple infos
    cdef readonly object e2e          # hdfra_rt.can.profile.E2eSpec or None

    cdef int decode_c(self, uint32_t frame_id, const uint8_t* data, int dlc,
                      double* values, int* msg_index) noexcept nogil
    cdef int encode_c(self, int msg_index, const double* values, uint8_t* out) noexcept nogil
    cdef int _index(self, object key) except -2

# Where a received signal goes (ControllerCodec.decode_into), resolved from the profile's roles
cdef enum Dest:
    D_NONE = 0
    D_POS = 1               # Measurement.joint_pos_rad[slot]
    D_PA = 2
    D_PB = 3
    D_STRAIN = 4            # Measurement.strain[slot]
    D_VSTATUS = 5           # Measurement.valve_status[slot]
    D_VCURRENT = 6
    D_SPOOL = 7
    D_ENC_STATUS = 8        # NodeHealth status fields
    D_PRES_STATUS = 9
    D_STRAIN_STATUS = 10
    D_HB = 11               # NodeHealth.nmt_state[slot] (+1 heartbeat)
    D_EMCY_CODE = 12        # NodeHealth.emcy_code[slot] (+1 EMCY)
    D_EMCY_REG = 13

# What a transmitted signal carries (ControllerCodec.encode_frame), resolved from the roles
cdef enum Src:
    S_ZERO = 0
    S_SETPOINT = 1          # Command.valve_current_a[slot] * gain
    S_CONTROL_WORD = 2      # Command.control_word[slot]

cdef struct RxMap:          # one received message
    int8_t n
    int8_t src[CODEC_MAX_SIGNALS]     # data index
    int8_t dst[CODEC_MAX_SIGNALS]     # Dest
    int8_t slot[CODEC_MAX_SIGNALS]
    uint32_t fresh                    # per-frame fresh bits set on acceptance

cdef struct TxMap:          # one frame built from a Command
    int16_t msg
    int8_t n
    int8_t src[CODEC_MAX_SIGNALS]     # Src, per data signal
    int8_t slot[CODEC_MAX_SIGNALS]
    double gain[CODEC_MAX_SIGNALS]
    uint8_t has_setpoint

cdef class ControllerCodec(Codec):
    cdef RxMap rx_map[CODEC_MAX_MESSAGES]
    cdef TxMap tx[CODEC_MAX_TX]
    cdef readonly int n_tx
    cdef double enc_offset[3]         # counts at angle 0 (encoder positions in counts)
    cdef double enc_rad_per_count[3]  # direction * 2 pi / counts per revolution
    cdef uint8_t enc_counts           # 1: the encoder role's unit is counts
    cdef int i_sync
    cdef int i_estop                  # -1: the profile has no E-stop frame
    cdef int i_heartbeat
    cdef int i_nmt
    cdef readonly bint sync_has_counter
    cdef NodeHealth health
    cdef readonly tuple node_names
    cdef readonly object profile

    cdef int decode_into(self, Measurement* meas, uint32_t frame_id, const uint8_t* data,
                         int dlc) noexcept nogil
    cdef int decode_message_into(self, Measurement* meas, object msg)
    cdef int encode_frame(self, int i, const Command* cmd, uint8_t* out) noexcept nogil
    cdef int encode_sync(self, uint8_t counter, uint8_t* out) noexcept nogil
    cdef int encode_heartbeat(self, uint8_t nmt_state, uint8_t* out) noexcept nogil
    cdef int encode_estop(self, uint8_t active, uint8_t reason, uint8_t* out) noexcept nogil

cdef class MeasurementBuffer:
    cdef Measurement m

cdef class CommandBuffer:
    cdef Command c
