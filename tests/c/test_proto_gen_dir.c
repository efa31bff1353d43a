/* proto_gen.c built as the board builds it (-DCFG_PROTO_PACK_HOST_TO_BOARD=0
 * -DCFG_PROTO_UNPACK_BOARD_TO_HOST=0): the dispatchers cover only the board's
 * own directions and refuse the others with their specific errors. */
#include "proto_gen.h"
#include "test_proto_util.h"

#if CFG_PROTO_PACK_HOST_TO_BOARD || CFG_PROTO_UNPACK_BOARD_TO_HOST
#error "build this test with both direction switches at 0"
#endif

int main(void)
{
    uint8_t p[PROTO_MAX_PAYLOAD] = {0};
    proto_msg_t m;
    memset(&m, 0, sizeof m);
    for (size_t k = 0; k < PROTO_MSG_COUNT; k++) {
        const proto_msg_info_t *info = &proto_msgs[k];
        int board_to_host = info->direction == PROTO_DIRECTION_BOARD_TO_HOST;
        int r = proto_unpack(info->id, p, info->fixed_size, &m);
        size_t n = proto_pack(info->id, &m, p);
        if (board_to_host) {
            CHECK_EQ_U(r, (unsigned long long)PROTO_ERR_DIRECTION);
            CHECK_EQ_U(n, info->fixed_size); /* the board sends these */
        } else {
            CHECK_EQ_U(r, PROTO_OK); /* the board receives these */
            CHECK_EQ_U(n, PROTO_PACK_ERROR);
        }
    }
    /* the per-message functions are all still there */
    proto_imu_t imu = {.t_us = 7};
    CHECK_EQ_U(proto_pack_imu(&imu, p), PROTO_LEN_IMU);
    CHECK_EQ_U(proto_unpack_imu(p, PROTO_LEN_IMU, &imu), PROTO_OK);
    CHECK_EQ_U(imu.t_us, 7u);
    CHECK_EQ_U(proto_unpack(0x7F, p, 0, &m), (unsigned long long)PROTO_ERR_UNKNOWN_ID);
    return test_proto_report("test_proto_gen_dir");
}
