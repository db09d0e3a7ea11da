/*
 * board_stub.c - a minimal rsm-wire v1 board in C (POSIX sockets), built on rsm_wire.h.
 *
 *   board_stub PORT PERIODS   UDP board on 0.0.0.0:PORT (0: any free port). Prints
 *                             "LISTENING <port>", waits for a HELLO (10 s), answers
 *                             HELLO_ACK, then in lockstep for k = 0 .. PERIODS-1 sends
 *                             MEAS k and waits up to 1 s for ACT k, which it applies over
 *                             period k+1 (a miss holds or zeroes by the HELLO's policy).
 *                             Then sends BYE and prints
 *                             "DONE periods=N misses=M bad_frames=B"; exit 0.
 *   board_stub --golden       Writes the golden frames (every kind) to stdout as records
 *                             [u32 LE length][frame bytes].
 *   board_stub --decode       Reads such records from stdin; for each prints one line:
 *                             "OK <hex of the C re-encoding> <decoded fields>" or
 *                             "ERR <code>" (the RSMW_ERR_* value).
 *
 * The load is a first-order RL circuit per phase (R = 0.5 ohm, L = 2 mH, U_dc = 48 V,
 * locked rotor), forward Euler over one period, driven by the received duty cycles:
 *   u_x = (d_x - (d_a + d_b + d_c) / 3) * U_dc,  i_x += (T / L) * (u_x - R * i_x).
 * Deterministic: the same duty cycles give the same bits.
 */
#define _POSIX_C_SOURCE 200809L

#include <arpa/inet.h>
#include <errno.h>
#include <netinet/in.h>
#include <poll.h>
#include <stdio.h>
#include <stdlib.h>
#include <sys/socket.h>
#include <time.h>
#include <unistd.h>

#include "rsm_wire.h"

#define STUB_R_OHM 0.5
#define STUB_L_H 2e-3
#define STUB_U_DC_V 48.0
#define STUB_INV_SQRT3 0.5773502691896258

static uint64_t now_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (uint64_t)ts.tv_sec * UINT64_C(1000000000) + (uint64_t)ts.tv_nsec;
}

static double from_bits(uint64_t bits)
{
    double v;
    memcpy(&v, &bits, sizeof v);
    return v;
}

static uint64_t to_bits(double v)
{
    uint64_t bits;
    memcpy(&bits, &v, sizeof bits);
    return bits;
}

/* ---- Golden frames: the same values as wire/tests/c_interop.rs ------------------------ */

static size_t golden_frame(int index, uint8_t *out)
{
    rsmw_header h;
    h.session_id = UINT64_C(0x0123456789ABCDEF);
    h.period = UINT64_C(1000) + (uint64_t)index;
    h.send_ns = UINT64_C(5000000000) + h.period;
    switch (index) {
    case 0: {
        rsmw_hello b;
        b.period_ns = 100000u;
        b.max_consecutive_misses = 3u;
        b.watchdog_periods = 40u;
        b.miss_policy = RSMW_MISS_ZERO;
        b.options = RSMW_OPT_WANT_TRUTH | RSMW_OPT_LOCKSTEP;
        return rsmw_encode_hello(out, &h, &b);
    }
    case 1: {
        rsmw_hello_ack b;
        memset(&b, 0, sizeof b);
        b.period_ns = 100000u;
        b.capabilities = RSMW_CAP_HAS_TRUTH | RSMW_CAP_LOCKSTEP;
        b.host_nonce = UINT64_C(0xFEEDFACECAFEBEEF);
        b.max_consecutive_misses = 3u;
        b.watchdog_periods = 40u;
        b.miss_policy = RSMW_MISS_HOLD;
        b.options = RSMW_OPT_WANT_TRUTH;
        memcpy(b.board_name, "c-board-stub", 12);
        return rsmw_encode_hello_ack(out, &h, &b);
    }
    case 2:
    case 3: {
        rsmw_meas b;
        memset(&b, 0, sizeof b);
        b.t_sample_ns = UINT64_C(123456789);
        b.i_abc_a[0] = 1.5;
        b.i_abc_a[1] = from_bits(UINT64_C(0x8000000000000000)); /* -0.0 */
        b.i_abc_a[2] = from_bits(UINT64_C(0x7FF800000000BEEF)); /* NaN with payload */
        b.theta_m_rad = 3.141592653589793;
        b.omega_m_rad_s = -104.71975511965977;
        b.u_dc_v = 560.25;
        b.board_status = RSMW_BS_ACTUATION_HELD | RSMW_BS_ACTUATION_LATE;
        b.applied_period = UINT64_C(998);
        b.update_ns = UINT64_C(123450000);
        b.last_act_period = UINT64_C(999);
        b.last_act_rx_ns = UINT64_C(123455555);
        b.acts_late = 7u;
        b.acts_missing = 11u;
        b.consecutive_misses = 1u;
        b.frames_bad = 2u;
        if (index == 3) {
            b.has_truth = 1;
            b.truth.t_s = 0.1001;
            b.truth.i_dq_a[0] = 2.5;
            b.truth.i_dq_a[1] = -7.25;
            b.truth.psi_dq_wb[0] = 0.125;
            b.truth.psi_dq_wb[1] = from_bits(UINT64_C(0x0000000000000001)); /* subnormal */
            b.truth.torque_rsm_nm = 3.75;
            b.truth.torque_load_nm = -3.5;
            b.truth.omega_m_rad_s = -104.71975511965977;
            b.truth.theta_m_rad = 3.141592653589793;
            b.truth.u_dc_v = 560.25;
            b.truth.u_applied_dq_v[0] = from_bits(UINT64_C(0xFFF0000000000000)); /* -inf */
            b.truth.u_applied_dq_v[1] = 12.0;
        }
        return rsmw_encode_meas(out, &h, &b);
    }
    case 4: {
        rsmw_act b;
        b.duty_abc[0] = 0.5;
        b.duty_abc[1] = 0.25;
        b.duty_abc[2] = from_bits(UINT64_C(0x8000000000000000));
        b.u_alpha_beta_v[0] = 100.5;
        b.u_alpha_beta_v[1] = from_bits(UINT64_C(0x7FF4000000000001)); /* signalling NaN */
        b.speed_ref_rad_s = 104.71975511965977;
        b.torque_ref_nm = 4.0;
        b.controller_status = UINT64_C(0x5);
        b.meas_send_ns = UINT64_C(123456999);
        b.host_rx_ns = UINT64_C(777000111);
        return rsmw_encode_act(out, &h, &b);
    }
    case 5: {
        rsmw_status b;
        b.reason = RSMW_STATUS_MISS_LIMIT;
        b.detail = 3u;
        b.board_status = RSMW_BS_WATCHDOG_SAFE_STATE | RSMW_BS_ACTUATION_ZEROED;
        b.last_act_period = RSMW_NO_PERIOD;
        b.last_act_rx_ns = 0u;
        return rsmw_encode_status(out, &h, &b);
    }
    case 6: {
        rsmw_bye b;
        b.reason = RSMW_BYE_VERSION_UNSUPPORTED;
        b.detail = RSMW_VERSION;
        return rsmw_encode_bye(out, &h, &b);
    }
    default: return 0u;
    }
}

static int write_record(const uint8_t *frame, size_t n)
{
    uint8_t len[4];
    rsmw_put_u32(len, (uint32_t)n);
    if (fwrite(len, 1, 4, stdout) != 4 || fwrite(frame, 1, n, stdout) != n) {
        return -1;
    }
    return 0;
}

static int run_golden(void)
{
    uint8_t buf[RSMW_MAX_FRAME_LEN];
    int i;
    for (i = 0; i < 7; i++) {
        size_t n = golden_frame(i, buf);
        if (n == 0u || write_record(buf, n) != 0) {
            return 1;
        }
    }
    return fflush(stdout) == 0 ? 0 : 1;
}

/* ---- --decode: C decodes Rust-encoded frames ------------------------------------------- */

static void print_f64s(const char *name, const double *v, int n)
{
    int i;
    for (i = 0; i < n; i++) {
        printf(" %s%d=%016llx", name, i, (unsigned long long)to_bits(v[i]));
    }
}

static void print_u(const char *name, uint64_t v)
{
    printf(" %s=%llu", name, (unsigned long long)v);
}

static void print_fields(const rsmw_frame *f)
{
    print_u("kind", f->kind);
    print_u("session", f->header.session_id);
    print_u("period", f->header.period);
    print_u("send_ns", f->header.send_ns);
    switch (f->kind) {
    case RSMW_KIND_HELLO: {
        const rsmw_hello *b = &f->u.hello;
        print_u("period_ns", b->period_ns);
        print_u("max_misses", b->max_consecutive_misses);
        print_u("watchdog", b->watchdog_periods);
        print_u("policy", b->miss_policy);
        print_u("options", b->options);
        break;
    }
    case RSMW_KIND_HELLO_ACK: {
        const rsmw_hello_ack *b = &f->u.hello_ack;
        int i;
        print_u("period_ns", b->period_ns);
        print_u("caps", b->capabilities);
        print_u("nonce", b->host_nonce);
        print_u("max_misses", b->max_consecutive_misses);
        print_u("watchdog", b->watchdog_periods);
        print_u("policy", b->miss_policy);
        print_u("options", b->options);
        printf(" name=");
        for (i = 0; i < (int)RSMW_BOARD_NAME_LEN; i++) {
            printf("%02x", b->board_name[i]);
        }
        break;
    }
    case RSMW_KIND_MEAS: {
        const rsmw_meas *b = &f->u.meas;
        print_u("t_sample_ns", b->t_sample_ns);
        print_f64s("i", b->i_abc_a, 3);
        print_f64s("theta", &b->theta_m_rad, 1);
        print_f64s("omega", &b->omega_m_rad_s, 1);
        print_f64s("udc", &b->u_dc_v, 1);
        print_u("status", b->board_status);
        print_u("applied", b->applied_period);
        print_u("update_ns", b->update_ns);
        print_u("last_act", b->last_act_period);
        print_u("last_act_rx", b->last_act_rx_ns);
        print_u("late", b->acts_late);
        print_u("missing", b->acts_missing);
        print_u("consecutive", b->consecutive_misses);
        print_u("bad", b->frames_bad);
        print_u("truth", (uint64_t)(b->has_truth != 0));
        if (b->has_truth) {
            const rsmw_truth *t = &b->truth;
            print_f64s("t_s", &t->t_s, 1);
            print_f64s("idq", t->i_dq_a, 2);
            print_f64s("psi", t->psi_dq_wb, 2);
            print_f64s("trsm", &t->torque_rsm_nm, 1);
            print_f64s("tload", &t->torque_load_nm, 1);
            print_f64s("tomega", &t->omega_m_rad_s, 1);
            print_f64s("ttheta", &t->theta_m_rad, 1);
            print_f64s("tudc", &t->u_dc_v, 1);
            print_f64s("uapp", t->u_applied_dq_v, 2);
        }
        break;
    }
    case RSMW_KIND_ACT: {
        const rsmw_act *b = &f->u.act;
        print_f64s("duty", b->duty_abc, 3);
        print_f64s("uab", b->u_alpha_beta_v, 2);
        print_f64s("speed_ref", &b->speed_ref_rad_s, 1);
        print_f64s("torque_ref", &b->torque_ref_nm, 1);
        print_u("ctrl_status", b->controller_status);
        print_u("meas_send_ns", b->meas_send_ns);
        print_u("host_rx_ns", b->host_rx_ns);
        break;
    }
    case RSMW_KIND_STATUS: {
        const rsmw_status *b = &f->u.status;
        print_u("reason", b->reason);
        print_u("detail", b->detail);
        print_u("status", b->board_status);
        print_u("last_act", b->last_act_period);
        print_u("last_act_rx", b->last_act_rx_ns);
        break;
    }
    default: {
        const rsmw_bye *b = &f->u.bye;
        print_u("reason", b->reason);
        print_u("detail", b->detail);
        break;
    }
    }
}

static int run_decode(void)
{
    static uint8_t buf[65536];
    uint8_t again[RSMW_MAX_FRAME_LEN];
    uint8_t lenb[4];
    while (fread(lenb, 1, 4, stdin) == 4) {
        uint32_t n = rsmw_get_u32(lenb);
        rsmw_frame f;
        int rc;
        if (n > sizeof buf || fread(buf, 1, n, stdin) != n) {
            fprintf(stderr, "board_stub: truncated record\n");
            return 1;
        }
        rc = rsmw_decode(buf, n, &f);
        if (rc != RSMW_OK) {
            printf("ERR %d\n", rc);
        } else {
            size_t m = rsmw_encode(again, sizeof again, &f);
            size_t i;
            printf("OK ");
            for (i = 0; i < m; i++) {
                printf("%02x", again[i]);
            }
            print_fields(&f);
            printf("\n");
        }
    }
    return fflush(stdout) == 0 ? 0 : 1;
}

/* ---- The UDP board ----------------------------------------------------------------------- */

typedef struct {
    int fd;
    struct sockaddr_in host;
    socklen_t host_len;
    uint64_t session;
    uint32_t bad_frames;
} board;

static int send_frame(board *b, const uint8_t *frame, size_t n)
{
    ssize_t sent = sendto(b->fd, frame, n, 0, (const struct sockaddr *)&b->host, b->host_len);
    return sent == (ssize_t)n ? 0 : -1;
}

/* Waits until `deadline_ns` for a datagram; returns its length, 0 on timeout, -1 on error. */
static ssize_t receive_until(board *b, uint8_t *buf, size_t cap, uint64_t deadline_ns,
                             struct sockaddr_in *from, socklen_t *from_len)
{
    for (;;) {
        struct pollfd p;
        uint64_t now = now_ns();
        int timeout_ms;
        int rc;
        if (now >= deadline_ns) {
            return 0;
        }
        timeout_ms = (int)((deadline_ns - now + 999999u) / 1000000u);
        p.fd = b->fd;
        p.events = POLLIN;
        p.revents = 0;
        rc = poll(&p, 1, timeout_ms);
        if (rc < 0) {
            if (errno == EINTR) {
                continue;
            }
            return -1;
        }
        if (rc == 0) {
            continue;
        }
        *from_len = sizeof *from;
        return recvfrom(b->fd, buf, cap, 0, (struct sockaddr *)from, from_len);
    }
}

static int run_board(unsigned port, uint64_t periods)
{
    board b;
    struct sockaddr_in addr;
    socklen_t addr_len = sizeof addr;
    uint8_t rx[RSMW_MAX_DATAGRAM_LEN + 1];
    uint8_t tx[RSMW_MAX_FRAME_LEN];
    rsmw_frame f;
    rsmw_hello hello;
    rsmw_hello_ack ack;
    rsmw_header h;
    double i_abc[3] = {0.0, 0.0, 0.0};
    double duty[3] = {0.5, 0.5, 0.5};
    double u_last[3] = {0.0, 0.0, 0.0};
    double dt, dt_over_l;
    uint64_t k, last_act_period = RSMW_NO_PERIOD, last_act_rx_ns = 0u;
    uint64_t applied_period = RSMW_NO_PERIOD;
    uint32_t misses = 0u, consecutive = 0u;
    int got_hello = 0;
    uint64_t hello_deadline;

    memset(&b, 0, sizeof b);
    b.fd = socket(AF_INET, SOCK_DGRAM, 0);
    if (b.fd < 0) {
        perror("board_stub: socket");
        return 1;
    }
    memset(&addr, 0, sizeof addr);
    addr.sin_family = AF_INET;
    addr.sin_addr.s_addr = htonl(INADDR_ANY);
    addr.sin_port = htons((uint16_t)port);
    if (bind(b.fd, (struct sockaddr *)&addr, sizeof addr) != 0 ||
        getsockname(b.fd, (struct sockaddr *)&addr, &addr_len) != 0) {
        perror("board_stub: bind");
        return 1;
    }
    printf("LISTENING %u\n", (unsigned)ntohs(addr.sin_port));
    fflush(stdout);

    /* The session id is chosen at the board's start: nonzero, different on each start. */
    {
        struct timespec ts;
        clock_gettime(CLOCK_REALTIME, &ts);
        b.session = (((uint64_t)ts.tv_sec << 32) ^ (uint64_t)ts.tv_nsec ^
                     ((uint64_t)getpid() << 16)) | UINT64_C(1);
    }

    hello_deadline = now_ns() + UINT64_C(10000000000);
    while (!got_hello) {
        struct sockaddr_in from;
        socklen_t from_len;
        ssize_t n = receive_until(&b, rx, sizeof rx, hello_deadline, &from, &from_len);
        int rc;
        if (n <= 0) {
            fprintf(stderr, "board_stub: no HELLO\n");
            return 3;
        }
        rc = rsmw_decode(rx, (size_t)n, &f);
        if (rc == RSMW_ERR_VERSION) {
            rsmw_bye bye;
            b.host = from;
            b.host_len = from_len;
            h.session_id = 0u;
            h.period = 0u;
            h.send_ns = now_ns();
            bye.reason = RSMW_BYE_VERSION_UNSUPPORTED;
            bye.detail = RSMW_VERSION;
            (void)send_frame(&b, tx, rsmw_encode_bye(tx, &h, &bye));
            fprintf(stderr, "board_stub: HELLO of version %u refused (speaks %u)\n",
                    (unsigned)f.version, (unsigned)RSMW_VERSION);
            b.bad_frames++;
            continue;
        }
        if (rc != RSMW_OK || f.kind != RSMW_KIND_HELLO) {
            b.bad_frames++;
            continue;
        }
        b.host = from;
        b.host_len = from_len;
        hello = f.u.hello;
        got_hello = 1;
        memset(&ack, 0, sizeof ack);
        ack.period_ns = hello.period_ns;
        ack.capabilities = RSMW_CAP_HAS_TRUTH | RSMW_CAP_LOCKSTEP;
        ack.host_nonce = f.header.session_id;
        ack.max_consecutive_misses = hello.max_consecutive_misses;
        ack.watchdog_periods = hello.watchdog_periods;
        ack.miss_policy = hello.miss_policy;
        ack.options = hello.options & (RSMW_OPT_WANT_TRUTH | RSMW_OPT_LOCKSTEP);
        memcpy(ack.board_name, "c-board-stub", 12);
        h.session_id = b.session;
        h.period = 0u;
        h.send_ns = now_ns();
        if (send_frame(&b, tx, rsmw_encode_hello_ack(tx, &h, &ack)) != 0) {
            perror("board_stub: send HELLO_ACK");
            return 1;
        }
    }

    dt = (double)ack.period_ns * 1e-9;
    dt_over_l = dt / STUB_L_H;
    for (k = 0; k < periods; k++) {
        rsmw_meas m;
        uint64_t deadline;
        int have_act = 0;
        int x;

        memset(&m, 0, sizeof m);
        m.t_sample_ns = now_ns();
        m.i_abc_a[0] = i_abc[0];
        m.i_abc_a[1] = i_abc[1];
        m.i_abc_a[2] = i_abc[2];
        m.theta_m_rad = 0.0;
        m.omega_m_rad_s = 0.0;
        m.u_dc_v = STUB_U_DC_V;
        m.board_status = 0u;
        if (k > 0u && applied_period != k - 1u) {
            m.board_status |= ack.miss_policy == RSMW_MISS_ZERO ? RSMW_BS_ACTUATION_ZEROED
                                                                : RSMW_BS_ACTUATION_HELD;
        }
        m.applied_period = applied_period;
        m.update_ns = m.t_sample_ns;
        m.last_act_period = last_act_period;
        m.last_act_rx_ns = last_act_rx_ns;
        m.acts_missing = misses;
        m.consecutive_misses = consecutive;
        m.frames_bad = b.bad_frames;
        if (ack.options & RSMW_OPT_WANT_TRUTH) {
            /* Locked rotor at theta = 0: dq = alpha-beta (amplitude-invariant Clarke). */
            m.has_truth = 1;
            m.truth.t_s = (double)k * dt;
            m.truth.i_dq_a[0] = (2.0 * i_abc[0] - i_abc[1] - i_abc[2]) / 3.0;
            m.truth.i_dq_a[1] = (i_abc[1] - i_abc[2]) * STUB_INV_SQRT3;
            m.truth.psi_dq_wb[0] = STUB_L_H * m.truth.i_dq_a[0];
            m.truth.psi_dq_wb[1] = STUB_L_H * m.truth.i_dq_a[1];
            m.truth.u_dc_v = STUB_U_DC_V;
            m.truth.u_applied_dq_v[0] = (2.0 * u_last[0] - u_last[1] - u_last[2]) / 3.0;
            m.truth.u_applied_dq_v[1] = (u_last[1] - u_last[2]) * STUB_INV_SQRT3;
        }
        h.session_id = b.session;
        h.period = k;
        h.send_ns = now_ns();
        if (send_frame(&b, tx, rsmw_encode_meas(tx, &h, &m)) != 0) {
            perror("board_stub: send MEAS");
            return 1;
        }

        deadline = now_ns() + UINT64_C(1000000000);
        while (!have_act) {
            struct sockaddr_in from;
            socklen_t from_len;
            ssize_t n = receive_until(&b, rx, sizeof rx, deadline, &from, &from_len);
            int rc;
            if (n < 0) {
                perror("board_stub: receive");
                return 1;
            }
            if (n == 0) {
                break; /* timeout: a miss */
            }
            rc = rsmw_decode(rx, (size_t)n, &f);
            if (rc != RSMW_OK || f.header.session_id != b.session) {
                b.bad_frames++;
                continue;
            }
            if (f.kind == RSMW_KIND_BYE) {
                printf("DONE periods=%llu misses=%u bad_frames=%u bye=%u\n",
                       (unsigned long long)k, misses, b.bad_frames, f.u.bye.reason);
                return 0;
            }
            if (f.kind != RSMW_KIND_ACT || f.header.period != k) {
                b.bad_frames++; /* stale, duplicate or unexpected */
                continue;
            }
            last_act_period = k;
            last_act_rx_ns = now_ns();
            duty[0] = f.u.act.duty_abc[0];
            duty[1] = f.u.act.duty_abc[1];
            duty[2] = f.u.act.duty_abc[2];
            applied_period = k;
            consecutive = 0u;
            have_act = 1;
        }
        if (!have_act) {
            misses++;
            consecutive++;
            if (ack.miss_policy == RSMW_MISS_ZERO) {
                duty[0] = duty[1] = duty[2] = 0.0;
                applied_period = RSMW_NO_PERIOD;
            }
        }
        /* Apply over period k+1: one Euler step of the RL load. */
        {
            double mean = (duty[0] + duty[1] + duty[2]) / 3.0;
            for (x = 0; x < 3; x++) {
                u_last[x] = (duty[x] - mean) * STUB_U_DC_V;
                i_abc[x] = i_abc[x] + dt_over_l * (u_last[x] - STUB_R_OHM * i_abc[x]);
            }
        }
    }

    {
        rsmw_bye bye;
        h.session_id = b.session;
        h.period = periods;
        h.send_ns = now_ns();
        bye.reason = RSMW_BYE_END_OF_RUN;
        bye.detail = 0u;
        if (send_frame(&b, tx, rsmw_encode_bye(tx, &h, &bye)) != 0) {
            perror("board_stub: send BYE");
            return 1;
        }
    }
    printf("DONE periods=%llu misses=%u bad_frames=%u\n", (unsigned long long)periods, misses,
           b.bad_frames);
    close(b.fd);
    return 0;
}

int main(int argc, char **argv)
{
    if (argc == 2 && strcmp(argv[1], "--golden") == 0) {
        return run_golden();
    }
    if (argc == 2 && strcmp(argv[1], "--decode") == 0) {
        return run_decode();
    }
    if (argc == 3) {
        char *end1;
        char *end2;
        unsigned long port = strtoul(argv[1], &end1, 10);
        unsigned long long periods = strtoull(argv[2], &end2, 10);
        if (*end1 == '\0' && *end2 == '\0' && port <= 65535u) {
            return run_board((unsigned)port, (uint64_t)periods);
        }
    }
    fprintf(stderr, "usage: board_stub PORT PERIODS | --golden | --decode\n");
    return 2;
}
