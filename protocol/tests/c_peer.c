/* A control-host side written from docs/protocol.md alone: it encodes a state frame to stdout,
 * then reads a command frame from stdin, checks it and prints its targets. */
#include <stdint.h>
#include <stdio.h>
#include <string.h>

#pragma pack(push, 1)
typedef struct {
    uint8_t  magic[4];
    uint16_t version;
    uint16_t kind;
    uint32_t payload_len;
    uint64_t seq;
    uint64_t robot_time_ns;
} hx_header_t;

typedef struct { float theta[3]; float cylinder[3]; float foot_force[3]; } hx_leg_state_t;

typedef struct {
    hx_header_t    h;
    uint32_t       robot_flags;
    uint32_t       missed_commands;
    float          imu_rpy[3], imu_gyro[3], imu_accel[3];
    float          supply_pressure, pump_flow;
    hx_leg_state_t legs[6];
    uint32_t       crc;
} hx_state_frame_t;

typedef struct {
    hx_header_t h;
    uint32_t    held_mask;
    uint16_t    target_kind;
    uint16_t    reserved;
    float       targets[6][3];
    uint32_t    crc;
} hx_command_frame_t;
#pragma pack(pop)

_Static_assert(sizeof(hx_state_frame_t) == 300, "state frame");
_Static_assert(sizeof(hx_command_frame_t) == 112, "command frame");

/* CRC-32/ISO-HDLC, bitwise */
static uint32_t crc32(const uint8_t *p, size_t n) {
    uint32_t c = 0xFFFFFFFFu;
    while (n--) {
        c ^= *p++;
        for (int k = 0; k < 8; k++) c = (c >> 1) ^ (0xEDB88320u & (0u - (c & 1u)));
    }
    return c ^ 0xFFFFFFFFu;
}

int main(void) {
    hx_state_frame_t s;
    memset(&s, 0, sizeof s);
    memcpy(s.h.magic, "HXMS", 4);
    s.h.version = 2;
    s.h.kind = 1;
    s.h.payload_len = 268;
    s.h.seq = 123456789012ull;
    s.h.robot_time_ns = 987654321ull;
    s.robot_flags = 5;
    s.missed_commands = 2;
    for (int i = 0; i < 3; i++) {
        s.imu_rpy[i] = 0.01f * (i + 1);
        s.imu_gyro[i] = -0.1f * (i + 1);
        s.imu_accel[i] = 9.81f * (i == 2);
    }
    for (int l = 0; l < 6; l++) {
        for (int j = 0; j < 3; j++) s.legs[l].theta[j] = 0.5f * l - 0.25f * j;
        for (int j = 0; j < 3; j++) s.legs[l].cylinder[j] = 0.125f * j;
        s.legs[l].foot_force[2] = 1000.0f * l;
    }
    s.supply_pressure = 12.5e6f;
    s.pump_flow = 0.0015f;
    s.crc = crc32((const uint8_t *)&s, sizeof s - 4);
    fwrite(&s, sizeof s, 1, stdout);
    fflush(stdout);

    hx_command_frame_t c;
    if (fread(&c, sizeof c, 1, stdin) != 1) return 3;
    if (memcmp(c.h.magic, "HXMS", 4) || c.h.version != 2 || c.h.kind != 2 || c.h.payload_len != 80) return 4;
    if (crc32((const uint8_t *)&c, sizeof c - 4) != c.crc) return 5;
    fprintf(stderr, "seq %llu held %u kind %u", (unsigned long long)c.h.seq, c.held_mask, c.target_kind);
    for (int l = 0; l < 6; l++) fprintf(stderr, " %.3f %.3f %.3f", c.targets[l][0], c.targets[l][1], c.targets[l][2]);
    fprintf(stderr, "\n");
    return 0;
}
