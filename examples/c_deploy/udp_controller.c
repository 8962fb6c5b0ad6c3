/* An exported controller (ctrl.h, ctrl.o: udp_plant.py writes them) closing its loop over UDP with a
 * plant served by palpate.diagrams.realtime.PlantServer (frames of palpate.diagrams.realtime.frames:
 * request <B command><Q sequence><d values...>, the reply echoes command and sequence).
 *
 *   udp_controller HOST PORT TICKS > trajectory.bin
 *
 * Every tick: the plant's last reply (p, v, f_sensed, p_filtered: 12 doubles) -> ctrl_step -> the
 * force f (3 doubles) in a STEP frame -> the plant's reply. Writes, per tick, the controller's
 * inputs and outputs (CTRL_N_INPUTS + CTRL_N_OUTPUTS doubles) to stdout. No Python here. */
#include <arpa/inet.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <sys/time.h>
#include <unistd.h>

#include "ctrl.h"

enum { STEP = 0, RESET = 1, CLOSE = 2, ERROR = 255, PLANT_OUTPUTS = 12, RETRIES = 3 };

static uint64_t sequence = 0;

/* Send command with n values and wait for the reply with the same sequence number (resent on a timeout). */
static int request(int fd, const struct sockaddr_in *to, unsigned char command, const double *values, int n,
                   double *reply, int n_reply)
{
    unsigned char frame[9 + 8 * 64], answer[9 + 8 * 64];
    uint64_t seq = ++sequence;
    frame[0] = command;
    memcpy(frame + 1, &seq, 8);                 /* little-endian on x86-64, as the frames are */
    memcpy(frame + 9, values, 8 * (size_t)n);
    for (int attempt = 0; attempt <= RETRIES; attempt++) {
        sendto(fd, frame, 9 + 8 * (size_t)n, 0, (const struct sockaddr *)to, sizeof *to);
        for (;;) {
            ssize_t got = recv(fd, answer, sizeof answer, 0);
            if (got < 0)
                break;                          /* timed out: send again */
            uint64_t echoed;
            memcpy(&echoed, answer + 1, 8);
            if (got < 9 || echoed != seq)
                continue;                       /* a late or doubled reply */
            if (answer[0] == ERROR) {
                fprintf(stderr, "plant refused: %.*s\n", (int)(got - 9), (const char *)(answer + 9));
                return -1;
            }
            if (got != 9 + 8 * n_reply)
                return -1;
            memcpy(reply, answer + 9, 8 * (size_t)n_reply);
            return 0;
        }
    }
    fprintf(stderr, "the plant did not answer\n");
    return -1;
}

int main(int argc, char **argv)
{
    if (argc != 4) {
        fprintf(stderr, "usage: %s HOST PORT TICKS\n", argv[0]);
        return 2;
    }
    struct sockaddr_in plant = {.sin_family = AF_INET, .sin_port = htons((uint16_t)atoi(argv[2]))};
    long ticks = atol(argv[3]);
    int fd = socket(AF_INET, SOCK_DGRAM, 0);
    struct timeval timeout = {.tv_sec = 0, .tv_usec = 200000};
    if (fd < 0 || inet_pton(AF_INET, argv[1], &plant.sin_addr) != 1)
        return 2;
    setsockopt(fd, SOL_SOCKET, SO_RCVTIMEO, &timeout, sizeof timeout);

    double in[PLANT_OUTPUTS], out[CTRL_N_OUTPUTS];
    ctrl_state *s = ctrl_new();
    if (s == NULL || request(fd, &plant, RESET, NULL, 0, in, PLANT_OUTPUTS) != 0)
        return 1;
    for (long k = 0; k < ticks; k++) {
        int rc = ctrl_step(s, in, out);         /* in: p, v, f_sensed, p_filtered, as the plant sends them */
        if (rc < 0) {
            fprintf(stderr, "ctrl_step: %s\n", ctrl_last_error(s));
            return 1;
        }
        fwrite(in, sizeof(double), CTRL_N_INPUTS, stdout);
        fwrite(out, sizeof(double), CTRL_N_OUTPUTS, stdout);
        if (request(fd, &plant, STEP, out, 3, in, PLANT_OUTPUTS) != 0)   /* out[0..3): the force f */
            return 1;
    }
    ctrl_free(s);
    close(fd);
    return 0;
}
