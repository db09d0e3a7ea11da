/*
 * rsm_wire.h - rsm-hil wire protocol v1, board side (C99, single header).
 *
 * Specification: docs/wire-protocol.md of the rsm-hil repository. This header is the
 * reference C implementation of it: frame layout constants and byte offsets, CRC-32,
 * little-endian encoding and decoding of every frame kind into caller buffers. No dynamic
 * memory, no I/O, nothing of libc beyond <stdint.h>, <stddef.h> and <string.h> (memcpy,
 * memset). Requires IEEE-754 binary64 `double` (checked at compile time); works on big-
 * and little-endian CPUs (bytes are assembled explicitly).
 *
 * Every frame: header (40 bytes) | payload (fixed per kind) | CRC-32 (4 bytes, IEEE,
 * over header and payload). All integers little-endian, all quantities binary64.
 *
 * Licensed under the Apache License, Version 2.0.
 */
#ifndef RSM_WIRE_H
#define RSM_WIRE_H

#include <stddef.h>
#include <stdint.h>
#include <string.h>

/* A compile-time check (C99 has no _Static_assert): the array size is -1 if it fails. */
typedef char rsmw_double_is_binary64[(sizeof(double) == 8 && sizeof(uint64_t) == 8) ? 1 : -1];

/* ---- Constants ------------------------------------------------------------------ */

#define RSMW_MAGIC0 0x52u /* 'R' */
#define RSMW_MAGIC1 0x53u /* 'S' */
#define RSMW_MAGIC2 0x4Du /* 'M' */
#define RSMW_MAGIC3 0x57u /* 'W' */
#define RSMW_VERSION 1u

#define RSMW_HEADER_LEN 40u
#define RSMW_CRC_LEN 4u
#define RSMW_PREFIX_LEN 8u
#define RSMW_MIN_DATAGRAM_LEN 44u
#define RSMW_MAX_DATAGRAM_LEN 1472u
#define RSMW_NO_PERIOD UINT64_C(0xFFFFFFFFFFFFFFFF)
#define RSMW_BOARD_NAME_LEN 32u

/* Frame kinds (header offset 6). */
#define RSMW_KIND_HELLO 1u
#define RSMW_KIND_HELLO_ACK 2u
#define RSMW_KIND_MEAS 3u
#define RSMW_KIND_ACT 4u
#define RSMW_KIND_STATUS 5u
#define RSMW_KIND_BYE 6u

/* Payload and frame lengths. */
#define RSMW_HELLO_PAYLOAD_LEN 24u
#define RSMW_HELLO_ACK_PAYLOAD_LEN 72u
#define RSMW_MEAS_PAYLOAD_LEN 208u
#define RSMW_ACT_PAYLOAD_LEN 80u
#define RSMW_STATUS_PAYLOAD_LEN 32u
#define RSMW_BYE_PAYLOAD_LEN 8u
#define RSMW_HELLO_FRAME_LEN 68u
#define RSMW_HELLO_ACK_FRAME_LEN 116u
#define RSMW_MEAS_FRAME_LEN 252u
#define RSMW_ACT_FRAME_LEN 124u
#define RSMW_STATUS_FRAME_LEN 76u
#define RSMW_BYE_FRAME_LEN 52u
#define RSMW_MAX_FRAME_LEN RSMW_MEAS_FRAME_LEN

/* Header byte offsets. */
#define RSMW_OFF_MAGIC 0u
#define RSMW_OFF_VERSION 4u
#define RSMW_OFF_KIND 6u
#define RSMW_OFF_SESSION_ID 8u
#define RSMW_OFF_PERIOD 16u
#define RSMW_OFF_SEND_NS 24u
#define RSMW_OFF_PAYLOAD_LEN 32u
#define RSMW_OFF_FLAGS 36u
#define RSMW_OFF_PAYLOAD 40u

/* HELLO byte offsets (from the frame start). */
#define RSMW_HELLO_OFF_PERIOD_NS 40u
#define RSMW_HELLO_OFF_MAX_CONSECUTIVE_MISSES 48u
#define RSMW_HELLO_OFF_WATCHDOG_PERIODS 52u
#define RSMW_HELLO_OFF_MISS_POLICY 56u
#define RSMW_HELLO_OFF_OPTIONS 60u
#define RSMW_HELLO_OFF_CRC 64u

/* HELLO_ACK byte offsets. */
#define RSMW_HELLO_ACK_OFF_PERIOD_NS 40u
#define RSMW_HELLO_ACK_OFF_CAPABILITIES 48u
#define RSMW_HELLO_ACK_OFF_HOST_NONCE 56u
#define RSMW_HELLO_ACK_OFF_MAX_CONSECUTIVE_MISSES 64u
#define RSMW_HELLO_ACK_OFF_WATCHDOG_PERIODS 68u
#define RSMW_HELLO_ACK_OFF_MISS_POLICY 72u
#define RSMW_HELLO_ACK_OFF_OPTIONS 76u
#define RSMW_HELLO_ACK_OFF_BOARD_NAME 80u
#define RSMW_HELLO_ACK_OFF_CRC 112u

/* MEAS byte offsets. */
#define RSMW_MEAS_OFF_T_SAMPLE_NS 40u
#define RSMW_MEAS_OFF_I_ABC_A 48u /* 3 x f64: a, b, c */
#define RSMW_MEAS_OFF_THETA_M_RAD 72u
#define RSMW_MEAS_OFF_OMEGA_M_RAD_S 80u
#define RSMW_MEAS_OFF_U_DC_V 88u
#define RSMW_MEAS_OFF_BOARD_STATUS 96u
#define RSMW_MEAS_OFF_APPLIED_PERIOD 104u
#define RSMW_MEAS_OFF_UPDATE_NS 112u
#define RSMW_MEAS_OFF_LAST_ACT_PERIOD 120u
#define RSMW_MEAS_OFF_LAST_ACT_RX_NS 128u
#define RSMW_MEAS_OFF_ACTS_LATE 136u
#define RSMW_MEAS_OFF_ACTS_MISSING 140u
#define RSMW_MEAS_OFF_CONSECUTIVE_MISSES 144u
#define RSMW_MEAS_OFF_FRAMES_BAD 148u
#define RSMW_MEAS_OFF_TRUTH 152u /* truth block, 96 bytes */
#define RSMW_MEAS_OFF_TRUTH_T_S 152u
#define RSMW_MEAS_OFF_TRUTH_I_DQ_A 160u /* 2 x f64 */
#define RSMW_MEAS_OFF_TRUTH_PSI_DQ_WB 176u /* 2 x f64 */
#define RSMW_MEAS_OFF_TRUTH_TORQUE_RSM_NM 192u
#define RSMW_MEAS_OFF_TRUTH_TORQUE_LOAD_NM 200u
#define RSMW_MEAS_OFF_TRUTH_OMEGA_M_RAD_S 208u
#define RSMW_MEAS_OFF_TRUTH_THETA_M_RAD 216u
#define RSMW_MEAS_OFF_TRUTH_U_DC_V 224u
#define RSMW_MEAS_OFF_TRUTH_U_APPLIED_DQ_V 232u /* 2 x f64 */
#define RSMW_MEAS_OFF_CRC 248u

/* ACT byte offsets. */
#define RSMW_ACT_OFF_DUTY_ABC 40u /* 3 x f64 */
#define RSMW_ACT_OFF_U_ALPHA_BETA_V 64u /* 2 x f64 */
#define RSMW_ACT_OFF_SPEED_REF_RAD_S 80u
#define RSMW_ACT_OFF_TORQUE_REF_NM 88u
#define RSMW_ACT_OFF_CONTROLLER_STATUS 96u
#define RSMW_ACT_OFF_MEAS_SEND_NS 104u
#define RSMW_ACT_OFF_HOST_RX_NS 112u
#define RSMW_ACT_OFF_CRC 120u

/* STATUS byte offsets. */
#define RSMW_STATUS_OFF_REASON 40u
#define RSMW_STATUS_OFF_DETAIL 44u
#define RSMW_STATUS_OFF_BOARD_STATUS 48u
#define RSMW_STATUS_OFF_LAST_ACT_PERIOD 56u
#define RSMW_STATUS_OFF_LAST_ACT_RX_NS 64u
#define RSMW_STATUS_OFF_CRC 72u

/* BYE byte offsets. */
#define RSMW_BYE_OFF_REASON 40u
#define RSMW_BYE_OFF_DETAIL 44u
#define RSMW_BYE_OFF_CRC 48u

/* Header flags. */
#define RSMW_FLAG_HAS_TRUTH 0x00000001u /* MEAS only */

/* Board status bits (MEAS, STATUS). */
#define RSMW_BS_ACTUATION_HELD UINT64_C(0x01)
#define RSMW_BS_ACTUATION_LATE UINT64_C(0x02)
#define RSMW_BS_TRIP UINT64_C(0x04)
#define RSMW_BS_WATCHDOG_SAFE_STATE UINT64_C(0x08)
#define RSMW_BS_ACTUATION_ZEROED UINT64_C(0x10)

/* HELLO / HELLO_ACK option bits. */
#define RSMW_OPT_WANT_TRUTH 0x00000001u
#define RSMW_OPT_LOCKSTEP 0x00000002u

/* HELLO_ACK capability bits. */
#define RSMW_CAP_HAS_TRUTH UINT64_C(0x01)
#define RSMW_CAP_LOCKSTEP UINT64_C(0x02)

/* Miss policies. */
#define RSMW_MISS_HOLD 0u
#define RSMW_MISS_ZERO 1u

/* STATUS reasons. */
#define RSMW_STATUS_MISS_LIMIT 1u
#define RSMW_STATUS_HOST_SILENT 2u
#define RSMW_STATUS_TRIP_OVERCURRENT 3u
#define RSMW_STATUS_TRIP_DC_LINK 4u
#define RSMW_STATUS_TRIP_OTHER 5u

/* BYE reasons. */
#define RSMW_BYE_END_OF_RUN 1u
#define RSMW_BYE_VERSION_UNSUPPORTED 2u
#define RSMW_BYE_HELLO_REJECTED 3u
#define RSMW_BYE_SHUTDOWN 4u
#define RSMW_BYE_PEER_SILENT 5u
#define RSMW_BYE_ERROR 6u

/* Decoder results, in the order of the checks. */
#define RSMW_OK 0
#define RSMW_ERR_TOO_SHORT (-1)
#define RSMW_ERR_TOO_LONG (-2)
#define RSMW_ERR_BAD_CRC (-3)
#define RSMW_ERR_BAD_MAGIC (-4)
#define RSMW_ERR_VERSION (-5)
#define RSMW_ERR_UNKNOWN_KIND (-6)
#define RSMW_ERR_LENGTH_MISMATCH (-7)
#define RSMW_ERR_RESERVED_FLAGS (-8)
#define RSMW_ERR_BAD_FIELD (-9)

/* ---- Types ------------------------------------------------------------------------ */

typedef struct {
    uint64_t session_id;
    uint64_t period;
    uint64_t send_ns;
} rsmw_header;

typedef struct {
    uint64_t period_ns;
    uint32_t max_consecutive_misses;
    uint32_t watchdog_periods;
    uint32_t miss_policy; /* RSMW_MISS_* */
    uint32_t options;     /* RSMW_OPT_* */
} rsmw_hello;

typedef struct {
    uint64_t period_ns;
    uint64_t capabilities; /* RSMW_CAP_* */
    uint64_t host_nonce;
    uint32_t max_consecutive_misses;
    uint32_t watchdog_periods;
    uint32_t miss_policy;
    uint32_t options;
    uint8_t board_name[RSMW_BOARD_NAME_LEN]; /* UTF-8, NUL-padded */
} rsmw_hello_ack;

typedef struct {
    double t_s;
    double i_dq_a[2];
    double psi_dq_wb[2];
    double torque_rsm_nm;
    double torque_load_nm;
    double omega_m_rad_s;
    double theta_m_rad;
    double u_dc_v;
    double u_applied_dq_v[2];
} rsmw_truth;

typedef struct {
    uint64_t t_sample_ns;
    double i_abc_a[3];
    double theta_m_rad;
    double omega_m_rad_s;
    double u_dc_v;
    uint64_t board_status; /* RSMW_BS_* */
    uint64_t applied_period;
    uint64_t update_ns;
    uint64_t last_act_period;
    uint64_t last_act_rx_ns;
    uint32_t acts_late;
    uint32_t acts_missing;
    uint32_t consecutive_misses;
    uint32_t frames_bad;
    int has_truth; /* nonzero: header flag HAS_TRUTH, `truth` valid */
    rsmw_truth truth;
} rsmw_meas;

typedef struct {
    double duty_abc[3];
    double u_alpha_beta_v[2];
    double speed_ref_rad_s;
    double torque_ref_nm;
    uint64_t controller_status;
    uint64_t meas_send_ns;
    uint64_t host_rx_ns;
} rsmw_act;

typedef struct {
    uint32_t reason; /* RSMW_STATUS_* */
    uint32_t detail;
    uint64_t board_status;
    uint64_t last_act_period;
    uint64_t last_act_rx_ns;
} rsmw_status;

typedef struct {
    uint32_t reason; /* RSMW_BYE_* */
    uint32_t detail;
} rsmw_bye;

/* A decoded frame. On RSMW_ERR_VERSION, `version` holds the frame's version. */
typedef struct {
    uint16_t version;
    uint16_t kind; /* RSMW_KIND_* */
    rsmw_header header;
    union {
        rsmw_hello hello;
        rsmw_hello_ack hello_ack;
        rsmw_meas meas;
        rsmw_act act;
        rsmw_status status;
        rsmw_bye bye;
    } u;
} rsmw_frame;

/* ---- CRC-32 (IEEE 802.3: reflected polynomial 0xEDB88320, init and final XOR ~0) ---- */

static const uint32_t rsmw_crc_table[256] = {
    0x00000000U, 0x77073096U, 0xEE0E612CU, 0x990951BAU, 0x076DC419U, 0x706AF48FU,
    0xE963A535U, 0x9E6495A3U, 0x0EDB8832U, 0x79DCB8A4U, 0xE0D5E91EU, 0x97D2D988U,
    0x09B64C2BU, 0x7EB17CBDU, 0xE7B82D07U, 0x90BF1D91U, 0x1DB71064U, 0x6AB020F2U,
    0xF3B97148U, 0x84BE41DEU, 0x1ADAD47DU, 0x6DDDE4EBU, 0xF4D4B551U, 0x83D385C7U,
    0x136C9856U, 0x646BA8C0U, 0xFD62F97AU, 0x8A65C9ECU, 0x14015C4FU, 0x63066CD9U,
    0xFA0F3D63U, 0x8D080DF5U, 0x3B6E20C8U, 0x4C69105EU, 0xD56041E4U, 0xA2677172U,
    0x3C03E4D1U, 0x4B04D447U, 0xD20D85FDU, 0xA50AB56BU, 0x35B5A8FAU, 0x42B2986CU,
    0xDBBBC9D6U, 0xACBCF940U, 0x32D86CE3U, 0x45DF5C75U, 0xDCD60DCFU, 0xABD13D59U,
    0x26D930ACU, 0x51DE003AU, 0xC8D75180U, 0xBFD06116U, 0x21B4F4B5U, 0x56B3C423U,
    0xCFBA9599U, 0xB8BDA50FU, 0x2802B89EU, 0x5F058808U, 0xC60CD9B2U, 0xB10BE924U,
    0x2F6F7C87U, 0x58684C11U, 0xC1611DABU, 0xB6662D3DU, 0x76DC4190U, 0x01DB7106U,
    0x98D220BCU, 0xEFD5102AU, 0x71B18589U, 0x06B6B51FU, 0x9FBFE4A5U, 0xE8B8D433U,
    0x7807C9A2U, 0x0F00F934U, 0x9609A88EU, 0xE10E9818U, 0x7F6A0DBBU, 0x086D3D2DU,
    0x91646C97U, 0xE6635C01U, 0x6B6B51F4U, 0x1C6C6162U, 0x856530D8U, 0xF262004EU,
    0x6C0695EDU, 0x1B01A57BU, 0x8208F4C1U, 0xF50FC457U, 0x65B0D9C6U, 0x12B7E950U,
    0x8BBEB8EAU, 0xFCB9887CU, 0x62DD1DDFU, 0x15DA2D49U, 0x8CD37CF3U, 0xFBD44C65U,
    0x4DB26158U, 0x3AB551CEU, 0xA3BC0074U, 0xD4BB30E2U, 0x4ADFA541U, 0x3DD895D7U,
    0xA4D1C46DU, 0xD3D6F4FBU, 0x4369E96AU, 0x346ED9FCU, 0xAD678846U, 0xDA60B8D0U,
    0x44042D73U, 0x33031DE5U, 0xAA0A4C5FU, 0xDD0D7CC9U, 0x5005713CU, 0x270241AAU,
    0xBE0B1010U, 0xC90C2086U, 0x5768B525U, 0x206F85B3U, 0xB966D409U, 0xCE61E49FU,
    0x5EDEF90EU, 0x29D9C998U, 0xB0D09822U, 0xC7D7A8B4U, 0x59B33D17U, 0x2EB40D81U,
    0xB7BD5C3BU, 0xC0BA6CADU, 0xEDB88320U, 0x9ABFB3B6U, 0x03B6E20CU, 0x74B1D29AU,
    0xEAD54739U, 0x9DD277AFU, 0x04DB2615U, 0x73DC1683U, 0xE3630B12U, 0x94643B84U,
    0x0D6D6A3EU, 0x7A6A5AA8U, 0xE40ECF0BU, 0x9309FF9DU, 0x0A00AE27U, 0x7D079EB1U,
    0xF00F9344U, 0x8708A3D2U, 0x1E01F268U, 0x6906C2FEU, 0xF762575DU, 0x806567CBU,
    0x196C3671U, 0x6E6B06E7U, 0xFED41B76U, 0x89D32BE0U, 0x10DA7A5AU, 0x67DD4ACCU,
    0xF9B9DF6FU, 0x8EBEEFF9U, 0x17B7BE43U, 0x60B08ED5U, 0xD6D6A3E8U, 0xA1D1937EU,
    0x38D8C2C4U, 0x4FDFF252U, 0xD1BB67F1U, 0xA6BC5767U, 0x3FB506DDU, 0x48B2364BU,
    0xD80D2BDAU, 0xAF0A1B4CU, 0x36034AF6U, 0x41047A60U, 0xDF60EFC3U, 0xA867DF55U,
    0x316E8EEFU, 0x4669BE79U, 0xCB61B38CU, 0xBC66831AU, 0x256FD2A0U, 0x5268E236U,
    0xCC0C7795U, 0xBB0B4703U, 0x220216B9U, 0x5505262FU, 0xC5BA3BBEU, 0xB2BD0B28U,
    0x2BB45A92U, 0x5CB36A04U, 0xC2D7FFA7U, 0xB5D0CF31U, 0x2CD99E8BU, 0x5BDEAE1DU,
    0x9B64C2B0U, 0xEC63F226U, 0x756AA39CU, 0x026D930AU, 0x9C0906A9U, 0xEB0E363FU,
    0x72076785U, 0x05005713U, 0x95BF4A82U, 0xE2B87A14U, 0x7BB12BAEU, 0x0CB61B38U,
    0x92D28E9BU, 0xE5D5BE0DU, 0x7CDCEFB7U, 0x0BDBDF21U, 0x86D3D2D4U, 0xF1D4E242U,
    0x68DDB3F8U, 0x1FDA836EU, 0x81BE16CDU, 0xF6B9265BU, 0x6FB077E1U, 0x18B74777U,
    0x88085AE6U, 0xFF0F6A70U, 0x66063BCAU, 0x11010B5CU, 0x8F659EFFU, 0xF862AE69U,
    0x616BFFD3U, 0x166CCF45U, 0xA00AE278U, 0xD70DD2EEU, 0x4E048354U, 0x3903B3C2U,
    0xA7672661U, 0xD06016F7U, 0x4969474DU, 0x3E6E77DBU, 0xAED16A4AU, 0xD9D65ADCU,
    0x40DF0B66U, 0x37D83BF0U, 0xA9BCAE53U, 0xDEBB9EC5U, 0x47B2CF7FU, 0x30B5FFE9U,
    0xBDBDF21CU, 0xCABAC28AU, 0x53B39330U, 0x24B4A3A6U, 0xBAD03605U, 0xCDD70693U,
    0x54DE5729U, 0x23D967BFU, 0xB3667A2EU, 0xC4614AB8U, 0x5D681B02U, 0x2A6F2B94U,
    0xB40BBE37U, 0xC30C8EA1U, 0x5A05DF1BU, 0x2D02EF8DU,
};

/* Continues a CRC-32: start with crc = 0 (rsmw_crc32 of nothing), feed chunks in order. */
static inline uint32_t rsmw_crc32_update(uint32_t crc, const uint8_t *p, size_t n)
{
    size_t i;
    crc = ~crc;
    for (i = 0; i < n; i++) {
        crc = rsmw_crc_table[(crc ^ p[i]) & 0xFFu] ^ (crc >> 8);
    }
    return ~crc;
}

static inline uint32_t rsmw_crc32(const uint8_t *p, size_t n)
{
    return rsmw_crc32_update(0u, p, n);
}

/* ---- Little-endian field access ---------------------------------------------------- */

static inline void rsmw_put_u16(uint8_t *p, uint16_t v)
{
    p[0] = (uint8_t)(v & 0xFFu);
    p[1] = (uint8_t)(v >> 8);
}

static inline void rsmw_put_u32(uint8_t *p, uint32_t v)
{
    int i;
    for (i = 0; i < 4; i++) {
        p[i] = (uint8_t)((v >> (8 * i)) & 0xFFu);
    }
}

static inline void rsmw_put_u64(uint8_t *p, uint64_t v)
{
    int i;
    for (i = 0; i < 8; i++) {
        p[i] = (uint8_t)((v >> (8 * i)) & 0xFFu);
    }
}

/* The bits of the double, unchanged (NaN payloads and -0.0 included). */
static inline void rsmw_put_f64(uint8_t *p, double v)
{
    uint64_t bits;
    memcpy(&bits, &v, sizeof bits);
    rsmw_put_u64(p, bits);
}

static inline uint16_t rsmw_get_u16(const uint8_t *p)
{
    return (uint16_t)((uint16_t)p[0] | (uint16_t)((uint16_t)p[1] << 8));
}

static inline uint32_t rsmw_get_u32(const uint8_t *p)
{
    return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) |
           ((uint32_t)p[3] << 24);
}

static inline uint64_t rsmw_get_u64(const uint8_t *p)
{
    uint64_t v = 0;
    int i;
    for (i = 7; i >= 0; i--) {
        v = (v << 8) | (uint64_t)p[i];
    }
    return v;
}

static inline double rsmw_get_f64(const uint8_t *p)
{
    uint64_t bits = rsmw_get_u64(p);
    double v;
    memcpy(&v, &bits, sizeof v);
    return v;
}

/* ---- Encoding ------------------------------------------------------------------------ */

/* Payload length of a kind, 0 if unknown. */
static inline uint32_t rsmw_payload_len(uint16_t kind)
{
    switch (kind) {
    case RSMW_KIND_HELLO: return RSMW_HELLO_PAYLOAD_LEN;
    case RSMW_KIND_HELLO_ACK: return RSMW_HELLO_ACK_PAYLOAD_LEN;
    case RSMW_KIND_MEAS: return RSMW_MEAS_PAYLOAD_LEN;
    case RSMW_KIND_ACT: return RSMW_ACT_PAYLOAD_LEN;
    case RSMW_KIND_STATUS: return RSMW_STATUS_PAYLOAD_LEN;
    case RSMW_KIND_BYE: return RSMW_BYE_PAYLOAD_LEN;
    default: return 0u;
    }
}

/* Frame length of a kind, 0 if unknown. */
static inline size_t rsmw_frame_len(uint16_t kind)
{
    uint32_t n = rsmw_payload_len(kind);
    return n == 0u ? 0u : (size_t)(RSMW_HEADER_LEN + n + RSMW_CRC_LEN);
}

static inline void rsmw_write_header(uint8_t *out, uint16_t kind, uint32_t flags,
                                     const rsmw_header *h)
{
    out[0] = RSMW_MAGIC0;
    out[1] = RSMW_MAGIC1;
    out[2] = RSMW_MAGIC2;
    out[3] = RSMW_MAGIC3;
    rsmw_put_u16(out + RSMW_OFF_VERSION, (uint16_t)RSMW_VERSION);
    rsmw_put_u16(out + RSMW_OFF_KIND, kind);
    rsmw_put_u64(out + RSMW_OFF_SESSION_ID, h->session_id);
    rsmw_put_u64(out + RSMW_OFF_PERIOD, h->period);
    rsmw_put_u64(out + RSMW_OFF_SEND_NS, h->send_ns);
    rsmw_put_u32(out + RSMW_OFF_PAYLOAD_LEN, rsmw_payload_len(kind));
    rsmw_put_u32(out + RSMW_OFF_FLAGS, flags);
}

/* Writes the CRC trailer of a frame of `len` bytes; returns len. */
static inline size_t rsmw_seal(uint8_t *out, size_t len)
{
    rsmw_put_u32(out + len - RSMW_CRC_LEN, rsmw_crc32(out, len - RSMW_CRC_LEN));
    return len;
}

/* Each rsmw_encode_KIND writes one frame into `out` (at least RSMW_KIND_FRAME_LEN bytes)
 * and returns its length. */
static inline size_t rsmw_encode_hello(uint8_t *out, const rsmw_header *h, const rsmw_hello *b)
{
    rsmw_write_header(out, RSMW_KIND_HELLO, 0u, h);
    rsmw_put_u64(out + RSMW_HELLO_OFF_PERIOD_NS, b->period_ns);
    rsmw_put_u32(out + RSMW_HELLO_OFF_MAX_CONSECUTIVE_MISSES, b->max_consecutive_misses);
    rsmw_put_u32(out + RSMW_HELLO_OFF_WATCHDOG_PERIODS, b->watchdog_periods);
    rsmw_put_u32(out + RSMW_HELLO_OFF_MISS_POLICY, b->miss_policy);
    rsmw_put_u32(out + RSMW_HELLO_OFF_OPTIONS, b->options);
    return rsmw_seal(out, RSMW_HELLO_FRAME_LEN);
}

static inline size_t rsmw_encode_hello_ack(uint8_t *out, const rsmw_header *h,
                                           const rsmw_hello_ack *b)
{
    rsmw_write_header(out, RSMW_KIND_HELLO_ACK, 0u, h);
    rsmw_put_u64(out + RSMW_HELLO_ACK_OFF_PERIOD_NS, b->period_ns);
    rsmw_put_u64(out + RSMW_HELLO_ACK_OFF_CAPABILITIES, b->capabilities);
    rsmw_put_u64(out + RSMW_HELLO_ACK_OFF_HOST_NONCE, b->host_nonce);
    rsmw_put_u32(out + RSMW_HELLO_ACK_OFF_MAX_CONSECUTIVE_MISSES, b->max_consecutive_misses);
    rsmw_put_u32(out + RSMW_HELLO_ACK_OFF_WATCHDOG_PERIODS, b->watchdog_periods);
    rsmw_put_u32(out + RSMW_HELLO_ACK_OFF_MISS_POLICY, b->miss_policy);
    rsmw_put_u32(out + RSMW_HELLO_ACK_OFF_OPTIONS, b->options);
    memcpy(out + RSMW_HELLO_ACK_OFF_BOARD_NAME, b->board_name, RSMW_BOARD_NAME_LEN);
    return rsmw_seal(out, RSMW_HELLO_ACK_FRAME_LEN);
}

static inline size_t rsmw_encode_meas(uint8_t *out, const rsmw_header *h, const rsmw_meas *b)
{
    int i;
    rsmw_write_header(out, RSMW_KIND_MEAS, b->has_truth ? RSMW_FLAG_HAS_TRUTH : 0u, h);
    rsmw_put_u64(out + RSMW_MEAS_OFF_T_SAMPLE_NS, b->t_sample_ns);
    for (i = 0; i < 3; i++) {
        rsmw_put_f64(out + RSMW_MEAS_OFF_I_ABC_A + 8 * i, b->i_abc_a[i]);
    }
    rsmw_put_f64(out + RSMW_MEAS_OFF_THETA_M_RAD, b->theta_m_rad);
    rsmw_put_f64(out + RSMW_MEAS_OFF_OMEGA_M_RAD_S, b->omega_m_rad_s);
    rsmw_put_f64(out + RSMW_MEAS_OFF_U_DC_V, b->u_dc_v);
    rsmw_put_u64(out + RSMW_MEAS_OFF_BOARD_STATUS, b->board_status);
    rsmw_put_u64(out + RSMW_MEAS_OFF_APPLIED_PERIOD, b->applied_period);
    rsmw_put_u64(out + RSMW_MEAS_OFF_UPDATE_NS, b->update_ns);
    rsmw_put_u64(out + RSMW_MEAS_OFF_LAST_ACT_PERIOD, b->last_act_period);
    rsmw_put_u64(out + RSMW_MEAS_OFF_LAST_ACT_RX_NS, b->last_act_rx_ns);
    rsmw_put_u32(out + RSMW_MEAS_OFF_ACTS_LATE, b->acts_late);
    rsmw_put_u32(out + RSMW_MEAS_OFF_ACTS_MISSING, b->acts_missing);
    rsmw_put_u32(out + RSMW_MEAS_OFF_CONSECUTIVE_MISSES, b->consecutive_misses);
    rsmw_put_u32(out + RSMW_MEAS_OFF_FRAMES_BAD, b->frames_bad);
    if (b->has_truth) {
        const rsmw_truth *t = &b->truth;
        rsmw_put_f64(out + RSMW_MEAS_OFF_TRUTH_T_S, t->t_s);
        rsmw_put_f64(out + RSMW_MEAS_OFF_TRUTH_I_DQ_A, t->i_dq_a[0]);
        rsmw_put_f64(out + RSMW_MEAS_OFF_TRUTH_I_DQ_A + 8, t->i_dq_a[1]);
        rsmw_put_f64(out + RSMW_MEAS_OFF_TRUTH_PSI_DQ_WB, t->psi_dq_wb[0]);
        rsmw_put_f64(out + RSMW_MEAS_OFF_TRUTH_PSI_DQ_WB + 8, t->psi_dq_wb[1]);
        rsmw_put_f64(out + RSMW_MEAS_OFF_TRUTH_TORQUE_RSM_NM, t->torque_rsm_nm);
        rsmw_put_f64(out + RSMW_MEAS_OFF_TRUTH_TORQUE_LOAD_NM, t->torque_load_nm);
        rsmw_put_f64(out + RSMW_MEAS_OFF_TRUTH_OMEGA_M_RAD_S, t->omega_m_rad_s);
        rsmw_put_f64(out + RSMW_MEAS_OFF_TRUTH_THETA_M_RAD, t->theta_m_rad);
        rsmw_put_f64(out + RSMW_MEAS_OFF_TRUTH_U_DC_V, t->u_dc_v);
        rsmw_put_f64(out + RSMW_MEAS_OFF_TRUTH_U_APPLIED_DQ_V, t->u_applied_dq_v[0]);
        rsmw_put_f64(out + RSMW_MEAS_OFF_TRUTH_U_APPLIED_DQ_V + 8, t->u_applied_dq_v[1]);
    } else {
        memset(out + RSMW_MEAS_OFF_TRUTH, 0, RSMW_MEAS_OFF_CRC - RSMW_MEAS_OFF_TRUTH);
    }
    return rsmw_seal(out, RSMW_MEAS_FRAME_LEN);
}

static inline size_t rsmw_encode_act(uint8_t *out, const rsmw_header *h, const rsmw_act *b)
{
    int i;
    rsmw_write_header(out, RSMW_KIND_ACT, 0u, h);
    for (i = 0; i < 3; i++) {
        rsmw_put_f64(out + RSMW_ACT_OFF_DUTY_ABC + 8 * i, b->duty_abc[i]);
    }
    rsmw_put_f64(out + RSMW_ACT_OFF_U_ALPHA_BETA_V, b->u_alpha_beta_v[0]);
    rsmw_put_f64(out + RSMW_ACT_OFF_U_ALPHA_BETA_V + 8, b->u_alpha_beta_v[1]);
    rsmw_put_f64(out + RSMW_ACT_OFF_SPEED_REF_RAD_S, b->speed_ref_rad_s);
    rsmw_put_f64(out + RSMW_ACT_OFF_TORQUE_REF_NM, b->torque_ref_nm);
    rsmw_put_u64(out + RSMW_ACT_OFF_CONTROLLER_STATUS, b->controller_status);
    rsmw_put_u64(out + RSMW_ACT_OFF_MEAS_SEND_NS, b->meas_send_ns);
    rsmw_put_u64(out + RSMW_ACT_OFF_HOST_RX_NS, b->host_rx_ns);
    return rsmw_seal(out, RSMW_ACT_FRAME_LEN);
}

static inline size_t rsmw_encode_status(uint8_t *out, const rsmw_header *h,
                                        const rsmw_status *b)
{
    rsmw_write_header(out, RSMW_KIND_STATUS, 0u, h);
    rsmw_put_u32(out + RSMW_STATUS_OFF_REASON, b->reason);
    rsmw_put_u32(out + RSMW_STATUS_OFF_DETAIL, b->detail);
    rsmw_put_u64(out + RSMW_STATUS_OFF_BOARD_STATUS, b->board_status);
    rsmw_put_u64(out + RSMW_STATUS_OFF_LAST_ACT_PERIOD, b->last_act_period);
    rsmw_put_u64(out + RSMW_STATUS_OFF_LAST_ACT_RX_NS, b->last_act_rx_ns);
    return rsmw_seal(out, RSMW_STATUS_FRAME_LEN);
}

static inline size_t rsmw_encode_bye(uint8_t *out, const rsmw_header *h, const rsmw_bye *b)
{
    rsmw_write_header(out, RSMW_KIND_BYE, 0u, h);
    rsmw_put_u32(out + RSMW_BYE_OFF_REASON, b->reason);
    rsmw_put_u32(out + RSMW_BYE_OFF_DETAIL, b->detail);
    return rsmw_seal(out, RSMW_BYE_FRAME_LEN);
}

/* Encodes any decoded/filled frame (f->kind selects the payload) into out[0..cap).
 * Returns the frame length, or 0 if the kind is unknown or cap is too small. */
static inline size_t rsmw_encode(uint8_t *out, size_t cap, const rsmw_frame *f)
{
    size_t n = rsmw_frame_len(f->kind);
    if (n == 0u || cap < n) {
        return 0u;
    }
    switch (f->kind) {
    case RSMW_KIND_HELLO: return rsmw_encode_hello(out, &f->header, &f->u.hello);
    case RSMW_KIND_HELLO_ACK: return rsmw_encode_hello_ack(out, &f->header, &f->u.hello_ack);
    case RSMW_KIND_MEAS: return rsmw_encode_meas(out, &f->header, &f->u.meas);
    case RSMW_KIND_ACT: return rsmw_encode_act(out, &f->header, &f->u.act);
    case RSMW_KIND_STATUS: return rsmw_encode_status(out, &f->header, &f->u.status);
    default: return rsmw_encode_bye(out, &f->header, &f->u.bye);
    }
}

/* ---- Decoding ------------------------------------------------------------------------ */

/* Decodes one datagram of `len` bytes into *out. Returns RSMW_OK or the first failing
 * check, in this order (the same as the Rust decoder):
 *   1. 44 <= len <= 1472                      else TOO_SHORT / TOO_LONG
 *   2. CRC-32 of buf[0..len-4] == trailer     else BAD_CRC
 *   3. magic "RSMW"                           else BAD_MAGIC
 *   4. version == 1                           else VERSION (out->version set)
 *   5. kind 1..6                              else UNKNOWN_KIND
 *   6. len == the kind's frame length         else TOO_SHORT / TOO_LONG
 *   7. header payload length == the kind's    else LENGTH_MISMATCH
 *   8. no undefined header flags              else RESERVED_FLAGS
 *   9. miss_policy 0/1; MEAS without HAS_TRUTH has an all-zero truth block  else BAD_FIELD
 * Never reads outside buf[0..len). */
static inline int rsmw_decode(const uint8_t *buf, size_t len, rsmw_frame *out)
{
    uint32_t flags;
    uint32_t allowed;
    size_t expected;
    int i;

    memset(out, 0, sizeof *out);
    if (len < RSMW_MIN_DATAGRAM_LEN) {
        return RSMW_ERR_TOO_SHORT;
    }
    if (len > RSMW_MAX_DATAGRAM_LEN) {
        return RSMW_ERR_TOO_LONG;
    }
    if (rsmw_crc32(buf, len - RSMW_CRC_LEN) != rsmw_get_u32(buf + len - RSMW_CRC_LEN)) {
        return RSMW_ERR_BAD_CRC;
    }
    if (buf[0] != RSMW_MAGIC0 || buf[1] != RSMW_MAGIC1 || buf[2] != RSMW_MAGIC2 ||
        buf[3] != RSMW_MAGIC3) {
        return RSMW_ERR_BAD_MAGIC;
    }
    out->version = rsmw_get_u16(buf + RSMW_OFF_VERSION);
    if (out->version != RSMW_VERSION) {
        return RSMW_ERR_VERSION;
    }
    out->kind = rsmw_get_u16(buf + RSMW_OFF_KIND);
    expected = rsmw_frame_len(out->kind);
    if (expected == 0u) {
        return RSMW_ERR_UNKNOWN_KIND;
    }
    if (len < expected) {
        return RSMW_ERR_TOO_SHORT;
    }
    if (len > expected) {
        return RSMW_ERR_TOO_LONG;
    }
    out->header.session_id = rsmw_get_u64(buf + RSMW_OFF_SESSION_ID);
    out->header.period = rsmw_get_u64(buf + RSMW_OFF_PERIOD);
    out->header.send_ns = rsmw_get_u64(buf + RSMW_OFF_SEND_NS);
    if (rsmw_get_u32(buf + RSMW_OFF_PAYLOAD_LEN) != rsmw_payload_len(out->kind)) {
        return RSMW_ERR_LENGTH_MISMATCH;
    }
    flags = rsmw_get_u32(buf + RSMW_OFF_FLAGS);
    allowed = out->kind == RSMW_KIND_MEAS ? RSMW_FLAG_HAS_TRUTH : 0u;
    if ((flags & ~allowed) != 0u) {
        return RSMW_ERR_RESERVED_FLAGS;
    }
    switch (out->kind) {
    case RSMW_KIND_HELLO: {
        rsmw_hello *b = &out->u.hello;
        b->period_ns = rsmw_get_u64(buf + RSMW_HELLO_OFF_PERIOD_NS);
        b->max_consecutive_misses = rsmw_get_u32(buf + RSMW_HELLO_OFF_MAX_CONSECUTIVE_MISSES);
        b->watchdog_periods = rsmw_get_u32(buf + RSMW_HELLO_OFF_WATCHDOG_PERIODS);
        b->miss_policy = rsmw_get_u32(buf + RSMW_HELLO_OFF_MISS_POLICY);
        b->options = rsmw_get_u32(buf + RSMW_HELLO_OFF_OPTIONS);
        if (b->miss_policy > RSMW_MISS_ZERO) {
            return RSMW_ERR_BAD_FIELD;
        }
        break;
    }
    case RSMW_KIND_HELLO_ACK: {
        rsmw_hello_ack *b = &out->u.hello_ack;
        b->period_ns = rsmw_get_u64(buf + RSMW_HELLO_ACK_OFF_PERIOD_NS);
        b->capabilities = rsmw_get_u64(buf + RSMW_HELLO_ACK_OFF_CAPABILITIES);
        b->host_nonce = rsmw_get_u64(buf + RSMW_HELLO_ACK_OFF_HOST_NONCE);
        b->max_consecutive_misses =
            rsmw_get_u32(buf + RSMW_HELLO_ACK_OFF_MAX_CONSECUTIVE_MISSES);
        b->watchdog_periods = rsmw_get_u32(buf + RSMW_HELLO_ACK_OFF_WATCHDOG_PERIODS);
        b->miss_policy = rsmw_get_u32(buf + RSMW_HELLO_ACK_OFF_MISS_POLICY);
        b->options = rsmw_get_u32(buf + RSMW_HELLO_ACK_OFF_OPTIONS);
        memcpy(b->board_name, buf + RSMW_HELLO_ACK_OFF_BOARD_NAME, RSMW_BOARD_NAME_LEN);
        if (b->miss_policy > RSMW_MISS_ZERO) {
            return RSMW_ERR_BAD_FIELD;
        }
        break;
    }
    case RSMW_KIND_MEAS: {
        rsmw_meas *b = &out->u.meas;
        b->t_sample_ns = rsmw_get_u64(buf + RSMW_MEAS_OFF_T_SAMPLE_NS);
        for (i = 0; i < 3; i++) {
            b->i_abc_a[i] = rsmw_get_f64(buf + RSMW_MEAS_OFF_I_ABC_A + 8 * i);
        }
        b->theta_m_rad = rsmw_get_f64(buf + RSMW_MEAS_OFF_THETA_M_RAD);
        b->omega_m_rad_s = rsmw_get_f64(buf + RSMW_MEAS_OFF_OMEGA_M_RAD_S);
        b->u_dc_v = rsmw_get_f64(buf + RSMW_MEAS_OFF_U_DC_V);
        b->board_status = rsmw_get_u64(buf + RSMW_MEAS_OFF_BOARD_STATUS);
        b->applied_period = rsmw_get_u64(buf + RSMW_MEAS_OFF_APPLIED_PERIOD);
        b->update_ns = rsmw_get_u64(buf + RSMW_MEAS_OFF_UPDATE_NS);
        b->last_act_period = rsmw_get_u64(buf + RSMW_MEAS_OFF_LAST_ACT_PERIOD);
        b->last_act_rx_ns = rsmw_get_u64(buf + RSMW_MEAS_OFF_LAST_ACT_RX_NS);
        b->acts_late = rsmw_get_u32(buf + RSMW_MEAS_OFF_ACTS_LATE);
        b->acts_missing = rsmw_get_u32(buf + RSMW_MEAS_OFF_ACTS_MISSING);
        b->consecutive_misses = rsmw_get_u32(buf + RSMW_MEAS_OFF_CONSECUTIVE_MISSES);
        b->frames_bad = rsmw_get_u32(buf + RSMW_MEAS_OFF_FRAMES_BAD);
        b->has_truth = (flags & RSMW_FLAG_HAS_TRUTH) != 0u;
        if (b->has_truth) {
            rsmw_truth *t = &b->truth;
            t->t_s = rsmw_get_f64(buf + RSMW_MEAS_OFF_TRUTH_T_S);
            t->i_dq_a[0] = rsmw_get_f64(buf + RSMW_MEAS_OFF_TRUTH_I_DQ_A);
            t->i_dq_a[1] = rsmw_get_f64(buf + RSMW_MEAS_OFF_TRUTH_I_DQ_A + 8);
            t->psi_dq_wb[0] = rsmw_get_f64(buf + RSMW_MEAS_OFF_TRUTH_PSI_DQ_WB);
            t->psi_dq_wb[1] = rsmw_get_f64(buf + RSMW_MEAS_OFF_TRUTH_PSI_DQ_WB + 8);
            t->torque_rsm_nm = rsmw_get_f64(buf + RSMW_MEAS_OFF_TRUTH_TORQUE_RSM_NM);
            t->torque_load_nm = rsmw_get_f64(buf + RSMW_MEAS_OFF_TRUTH_TORQUE_LOAD_NM);
            t->omega_m_rad_s = rsmw_get_f64(buf + RSMW_MEAS_OFF_TRUTH_OMEGA_M_RAD_S);
            t->theta_m_rad = rsmw_get_f64(buf + RSMW_MEAS_OFF_TRUTH_THETA_M_RAD);
            t->u_dc_v = rsmw_get_f64(buf + RSMW_MEAS_OFF_TRUTH_U_DC_V);
            t->u_applied_dq_v[0] = rsmw_get_f64(buf + RSMW_MEAS_OFF_TRUTH_U_APPLIED_DQ_V);
            t->u_applied_dq_v[1] = rsmw_get_f64(buf + RSMW_MEAS_OFF_TRUTH_U_APPLIED_DQ_V + 8);
        } else {
            size_t k;
            for (k = RSMW_MEAS_OFF_TRUTH; k < RSMW_MEAS_OFF_CRC; k++) {
                if (buf[k] != 0u) {
                    return RSMW_ERR_BAD_FIELD;
                }
            }
        }
        break;
    }
    case RSMW_KIND_ACT: {
        rsmw_act *b = &out->u.act;
        for (i = 0; i < 3; i++) {
            b->duty_abc[i] = rsmw_get_f64(buf + RSMW_ACT_OFF_DUTY_ABC + 8 * i);
        }
        b->u_alpha_beta_v[0] = rsmw_get_f64(buf + RSMW_ACT_OFF_U_ALPHA_BETA_V);
        b->u_alpha_beta_v[1] = rsmw_get_f64(buf + RSMW_ACT_OFF_U_ALPHA_BETA_V + 8);
        b->speed_ref_rad_s = rsmw_get_f64(buf + RSMW_ACT_OFF_SPEED_REF_RAD_S);
        b->torque_ref_nm = rsmw_get_f64(buf + RSMW_ACT_OFF_TORQUE_REF_NM);
        b->controller_status = rsmw_get_u64(buf + RSMW_ACT_OFF_CONTROLLER_STATUS);
        b->meas_send_ns = rsmw_get_u64(buf + RSMW_ACT_OFF_MEAS_SEND_NS);
        b->host_rx_ns = rsmw_get_u64(buf + RSMW_ACT_OFF_HOST_RX_NS);
        break;
    }
    case RSMW_KIND_STATUS: {
        rsmw_status *b = &out->u.status;
        b->reason = rsmw_get_u32(buf + RSMW_STATUS_OFF_REASON);
        b->detail = rsmw_get_u32(buf + RSMW_STATUS_OFF_DETAIL);
        b->board_status = rsmw_get_u64(buf + RSMW_STATUS_OFF_BOARD_STATUS);
        b->last_act_period = rsmw_get_u64(buf + RSMW_STATUS_OFF_LAST_ACT_PERIOD);
        b->last_act_rx_ns = rsmw_get_u64(buf + RSMW_STATUS_OFF_LAST_ACT_RX_NS);
        break;
    }
    default: {
        rsmw_bye *b = &out->u.bye;
        b->reason = rsmw_get_u32(buf + RSMW_BYE_OFF_REASON);
        b->detail = rsmw_get_u32(buf + RSMW_BYE_OFF_DETAIL);
        break;
    }
    }
    return RSMW_OK;
}

#endif /* RSM_WIRE_H */
