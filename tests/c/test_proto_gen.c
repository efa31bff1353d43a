/* Host unit tests of the generated codec board/core/proto_gen.[ch]: wire
 * layout (little-endian, packed), pack/unpack round trips for every message,
 * length checks, the message table and the canonical formatter. */
#include "proto_gen.h"
#include "test_proto_util.h"

static void test_imu_layout(void)
{
    proto_imu_t m = {
        .t_us = 0x04030201u,
        .accel = {-2, 0x1234, -32768},
        .gyro = {1, -1, 32767},
        .temp = -300,
    };
    uint8_t p[PROTO_MAXLEN_IMU];
    CHECK_EQ_U(proto_pack_imu(&m, p), 18u);
    static const uint8_t want[18] = {
        0x01, 0x02, 0x03, 0x04,             /* t_us LE */
        0xFE, 0xFF, 0x34, 0x12, 0x00, 0x80, /* accel: -2, 0x1234, -32768 */
        0x01, 0x00, 0xFF, 0xFF, 0xFF, 0x7F, /* gyro: 1, -1, 32767 */
        0xD4, 0xFE,                         /* temp -300 */
    };
    CHECK_MEM(p, want, 18);
    proto_imu_t back;
    memset(&back, 0xAA, sizeof back);
    CHECK_EQ_U(proto_unpack_imu(p, 18, &back), PROTO_OK);
    CHECK_EQ_U(back.t_us, m.t_us);
    CHECK(back.accel[0] == -2 && back.accel[1] == 0x1234 && back.accel[2] == -32768);
    CHECK(back.gyro[0] == 1 && back.gyro[1] == -1 && back.gyro[2] == 32767);
    CHECK(back.temp == -300);
    char text[200];
    CHECK_EQ_U(proto_format(PROTO_ID_IMU, (const proto_msg_t *)&back, text, sizeof text),
               strlen("IMU t_us=67305985 accel=[-2,4660,-32768] gyro=[1,-1,32767] temp=-300"));
    CHECK_EQ_STR(text, "IMU t_us=67305985 accel=[-2,4660,-32768] gyro=[1,-1,32767] temp=-300");
    /* wrong lengths leave the struct untouched */
    proto_imu_t untouched;
    memset(&untouched, 0x5A, sizeof untouched);
    proto_imu_t copy = untouched;
    CHECK_EQ_U(proto_unpack_imu(p, 17, &untouched), (unsigned long long)PROTO_ERR_LENGTH);
    CHECK_EQ_U(proto_unpack_imu(p, 19, &untouched), (unsigned long long)PROTO_ERR_LENGTH);
    CHECK_MEM(&untouched, &copy, sizeof copy);
}

static void test_hello_and_wide_types(void)
{
    proto_hello_t h = {0};
    h.proto_version = PROTO_VERSION;
    h.catalogue_hash = PROTO_CATALOGUE_HASH;
    h.board_id = PROTO_BOARD_ID;
    h.capabilities = 1u << PROTO_CAPABILITY_WATCHDOG;
    uint8_t p[PROTO_MAX_PAYLOAD];
    size_t n = proto_pack_hello(&h, p);
    CHECK_EQ_U(n, PROTO_LEN_HELLO);
    /* frozen layout (catalogue: HELLO keeps its leading fields forever) */
    CHECK_EQ_U(p[0], PROTO_VERSION);
    CHECK_EQ_U((uint32_t)p[1] | (uint32_t)p[2] << 8 | (uint32_t)p[3] << 16 | (uint32_t)p[4] << 24,
               PROTO_CATALOGUE_HASH);
    /* TIMESYNC: two u64 */
    proto_timesync_t t = {.host_time_ns = 0x0102030405060708ull, .board_time_us = UINT64_MAX - 1};
    CHECK_EQ_U(proto_pack_timesync(&t, p), 16u);
    static const uint8_t want[16] = {8, 7, 6, 5, 4, 3, 2, 1, 0xFE, 0xFF, 0xFF, 0xFF,
                                     0xFF, 0xFF, 0xFF, 0xFF};
    CHECK_MEM(p, want, 16);
    char text[200];
    proto_msg_t m;
    CHECK_EQ_U(proto_unpack(PROTO_ID_TIMESYNC, p, 16, &m), PROTO_OK);
    proto_format(PROTO_ID_TIMESYNC, &m, text, sizeof text);
    CHECK_EQ_STR(text, "TIMESYNC host_time_ns=72623859790382856 board_time_us=18446744073709551614");
    /* f32: IEEE-754 bits little-endian, formatted as their hex */
    proto_rpm_t r = {.t_us = 5, .rpm = {1.5f, -0.0f}, .stale = 2};
    CHECK_EQ_U(proto_pack_rpm(&r, p), 13u);
    static const uint8_t want_rpm[13] = {5, 0, 0, 0, 0x00, 0x00, 0xC0, 0x3F,
                                         0x00, 0x00, 0x00, 0x80, 2};
    CHECK_MEM(p, want_rpm, 13);
    CHECK_EQ_U(proto_unpack(PROTO_ID_RPM, p, 13, &m), PROTO_OK);
    proto_format(PROTO_ID_RPM, &m, text, sizeof text);
    CHECK_EQ_STR(text, "RPM t_us=5 rpm=[0x3fc00000,0x80000000] stale=2");
    /* i32 extremes, INT64-range formatting of negative numbers */
    proto_loadcell_t lc = {.t_us = 0, .raw = {INT32_MIN, -8388608}, .value = {0, 0}, .status = 0};
    CHECK_EQ_U(proto_pack_loadcell(&lc, p), PROTO_LEN_LOADCELL);
    CHECK_EQ_U(proto_unpack(PROTO_ID_LOADCELL, p, PROTO_LEN_LOADCELL, &m), PROTO_OK);
    CHECK(m.loadcell.raw[0] == INT32_MIN && m.loadcell.raw[1] == -8388608);
    proto_format(PROTO_ID_LOADCELL, &m, text, sizeof text);
    CHECK_EQ_STR(text, "LOADCELL t_us=0 raw=[-2147483648,-8388608] value=[0x00000000,0x00000000] "
                       "status=0");
}

static void test_tail(void)
{
    proto_text_t t = {.severity = PROTO_SEVERITY_WARNING};
    memcpy(t.text, "hi\n", 3);
    t.text_len = 3;
    uint8_t p[PROTO_MAX_PAYLOAD];
    CHECK_EQ_U(proto_pack_text(&t, p), 4u);
    CHECK_MEM(p, "\x04hi\n", 4);
    proto_msg_t m;
    CHECK_EQ_U(proto_unpack(PROTO_ID_TEXT, p, 4, &m), PROTO_OK);
    CHECK_EQ_U(m.text.text_len, 3u);
    char text[600];
    proto_format(PROTO_ID_TEXT, &m, text, sizeof text);
    CHECK_EQ_STR(text, "TEXT severity=4 text=68690a");
    CHECK_EQ_U(proto_unpack(PROTO_ID_TEXT, p, 1, &m), PROTO_OK);
    CHECK_EQ_U(m.text.text_len, 0u);
    proto_format(PROTO_ID_TEXT, &m, text, sizeof text);
    CHECK_EQ_STR(text, "TEXT severity=4 text=");
    /* the longest tail, and one past it */
    t.text_len = 200;
    memset(t.text, 'x', 200);
    CHECK_EQ_U(proto_pack_text(&t, p), PROTO_MAXLEN_TEXT);
    CHECK_EQ_U(PROTO_MAXLEN_TEXT, 201u);
    CHECK_EQ_U(proto_unpack(PROTO_ID_TEXT, p, 201, &m), PROTO_OK);
    CHECK_EQ_U(m.text.text_len, 200u);
    CHECK_EQ_U(proto_unpack(PROTO_ID_TEXT, p, 202, &m), (unsigned long long)PROTO_ERR_LENGTH);
    CHECK_EQ_U(proto_unpack(PROTO_ID_TEXT, p, 0, &m), (unsigned long long)PROTO_ERR_LENGTH);
    t.text_len = 201;
    CHECK_EQ_U(proto_pack_text(&t, p), PROTO_PACK_ERROR);
}

static void test_table(void)
{
    CHECK_EQ_U(PROTO_MSG_COUNT, sizeof proto_msgs / sizeof proto_msgs[0]);
    unsigned found = 0;
    for (unsigned id = 0; id < 256; id++) {
        const proto_msg_info_t *info = proto_msg_info((uint8_t)id);
        if (info == NULL) {
            continue;
        }
        found++;
        CHECK_EQ_U(info->id, id);
        CHECK(info >= proto_msgs && info < proto_msgs + PROTO_MSG_COUNT);
        CHECK(info->fixed_size + info->max_tail <= PROTO_MAX_PAYLOAD);
    }
    CHECK_EQ_U(found, PROTO_MSG_COUNT);
    for (size_t i = 1; i < PROTO_MSG_COUNT; i++) {
        CHECK(proto_msgs[i - 1].id < proto_msgs[i].id);
    }
    CHECK(proto_msg_info(0) == NULL);
    CHECK(proto_msg_info(0xFF) == NULL);
    const proto_msg_info_t *imu = proto_msg_info(PROTO_ID_IMU);
    CHECK(imu != NULL);
    if (imu) {
        CHECK_EQ_STR(imu->name, "IMU");
        CHECK_EQ_U(imu->fixed_size, 18u);
        CHECK_EQ_U(imu->max_tail, 0u);
        CHECK_EQ_U(imu->direction, PROTO_DIRECTION_BOARD_TO_HOST);
        CHECK_EQ_U(imu->rate_hz, 1000u);
        CHECK_EQ_U(imu->reply_id, 0u);
    }
    const proto_msg_info_t *arm = proto_msg_info(PROTO_ID_ARM);
    CHECK(arm && arm->reply_id == PROTO_ID_ACK && arm->direction == PROTO_DIRECTION_HOST_TO_BOARD);
    const proto_msg_info_t *hr = proto_msg_info(PROTO_ID_HELLO_REQ);
    CHECK(hr && hr->reply_id == PROTO_ID_HELLO && hr->id == 0x01);
    const proto_msg_info_t *so = proto_msg_info(PROTO_ID_SET_OUTPUTS);
    CHECK(so && so->reply_id == 0 && so->fixed_size == 17);
    const proto_msg_info_t *tx = proto_msg_info(PROTO_ID_TEXT);
    CHECK(tx && tx->fixed_size == 1 && tx->max_tail == 200);
    /* SPEC.md 1: IMU 18 payload bytes, IMU_BATCH 8 samples in 104 + 8 framing */
    CHECK_EQ_U(PROTO_LEN_IMU_BATCH + 8u, 112u);
    CHECK_EQ_U(PROTO_NACK_BAD_LENGTH, 2u);
    CHECK_EQ_U(PROTO_ARM_MAGIC, 0x214D5241u);
}

static void test_round_trips(void)
{
    /* every message, random payloads of every legal length: unpack then pack
     * gives the same bytes, format fits, and illegal lengths are refused */
    uint32_t s = 1234;
    static uint8_t p[PROTO_MAX_PAYLOAD + 2], q[PROTO_MAX_PAYLOAD + 2];
    char text[2048];
    for (size_t k = 0; k < PROTO_MSG_COUNT; k++) {
        const proto_msg_info_t *info = &proto_msgs[k];
        for (size_t len = info->fixed_size; len <= (size_t)info->fixed_size + info->max_tail; len++) {
            for (int round = 0; round < 8; round++) {
                for (size_t i = 0; i < len; i++) {
                    p[i] = (uint8_t)test_rand(&s);
                }
                proto_msg_t m;
                CHECK_EQ_U(proto_unpack(info->id, p, len, &m), PROTO_OK);
                memset(q, 0xCC, sizeof q);
                CHECK_EQ_U(proto_pack(info->id, &m, q), len);
                CHECK_MEM(q, p, len);
                CHECK_EQ_U(q[len], 0xCCu); /* writes nothing past its length */
                size_t tl = proto_format(info->id, &m, text, sizeof text);
                CHECK(tl > 0 && tl == strlen(text));
                CHECK(strncmp(text, info->name, strlen(info->name)) == 0);
                /* too small an output buffer: "" and 0 */
                CHECK_EQ_U(proto_format(info->id, &m, text, tl), 0u);
                CHECK_EQ_STR(text, "");
                CHECK_EQ_U(proto_format(info->id, &m, text, tl + 1), tl);
            }
        }
        proto_msg_t m;
        if (info->fixed_size > 0) {
            CHECK_EQ_U(proto_unpack(info->id, p, info->fixed_size - 1u, &m),
                       (unsigned long long)PROTO_ERR_LENGTH);
        }
        CHECK_EQ_U(proto_unpack(info->id, p, (size_t)info->fixed_size + info->max_tail + 1u, &m),
                   (unsigned long long)PROTO_ERR_LENGTH);
    }
    proto_msg_t m;
    CHECK_EQ_U(proto_unpack(0x7F, p, 0, &m), (unsigned long long)PROTO_ERR_UNKNOWN_ID);
    CHECK_EQ_U(proto_pack(0x7F, &m, p), PROTO_PACK_ERROR);
    CHECK_EQ_U(proto_format(0x7F, &m, text, sizeof text), 0u);
    CHECK_EQ_U(proto_format(PROTO_ID_DISARM, &m, text, 0), 0u);
    CHECK_EQ_U(proto_format(PROTO_ID_DISARM, &m, text, sizeof text), 6u);
    CHECK_EQ_STR(text, "DISARM");
}

int main(void)
{
    test_imu_layout();
    test_hello_and_wide_types();
    test_tail();
    test_table();
    test_round_trips();
    return test_proto_report("test_proto_gen");
}
