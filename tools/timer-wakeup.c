/* How late an hrtimer wait (ppoll, 800 us) wakes on this machine: p50, p99, max.
   cc -O2 -o /tmp/timer-wakeup tools/timer-wakeup.c && /tmp/timer-wakeup [fifo]
   Run it once plain and once holding /dev/cpu_dma_latency at 0 to see the idle states' cost. */
#define _GNU_SOURCE
#include <poll.h>
#include <sched.h>
#include <stdio.h>
#include <stdlib.h>
#include <sys/prctl.h>
#include <sys/socket.h>
#include <time.h>

static long long now(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return t.tv_sec * 1000000000LL + t.tv_nsec;
}

static int cmp(const void *a, const void *b) {
    long long x = *(const long long *)a, y = *(const long long *)b;
    return x < y ? -1 : x > y;
}

int main(int argc, char **argv) {
    enum { N = 3000 };
    static long long late[N];
    int fifo = argc > 1, sv[2];
    prctl(PR_SET_TIMERSLACK, 1, 0, 0, 0);
    if (fifo) {
        struct sched_param p = {.sched_priority = 45};
        if (sched_setscheduler(0, SCHED_FIFO, &p)) perror("SCHED_FIFO");
    }
    socketpair(AF_UNIX, SOCK_DGRAM, 0, sv);
    for (int i = 0; i < N; i++) {
        long long d = now() + 800000, r = d - now();
        struct pollfd p = {sv[0], POLLIN, 0};
        struct timespec ts = {r / 1000000000, r % 1000000000}, gap = {0, 200000};
        ppoll(&p, 1, &ts, NULL);
        late[i] = now() - d;
        nanosleep(&gap, NULL);
    }
    qsort(late, N, sizeof late[0], cmp);
    printf("fifo=%d late p50 %.1f us p99 %.1f us max %.1f us\n", fifo, late[N / 2] / 1e3,
           late[N * 99 / 100] / 1e3, late[N - 1] / 1e3);
    return 0;
}
