/* The machine's floor for the network lab's round trip (design §11.8): a bare C ping-pong
 * over loopback with the SimApp message sizes of bench_network.py's Python floor (three
 * 2 KiB messages out, one back) at 1024 Hz, with no Python and no rtdst code.
 *
 *   floor_pingpong server tcp|udp block|spin      prints its port, echoes until the client goes
 *   floor_pingpong client tcp|udp block|spin PORT COUNT OUT.f64
 *                                                 COUNT paced round trips, µs as float64 to OUT
 *   floor_pingpong simapp tcp|udp block|spin      a minimal SimApp site server (one client at a time):
 *                                                 (UDP: the one-byte hello answered) the 11-int32
 *                                                 ID message, then dataSize-float64
 *                                                 messages; answers actions 6-15 with zeros,
 *                                                 ends on 98/99 — the lab end as a C program
 *                                                 (OpenFresco's site server is one), so that
 *                                                 rtdst's client is measured against it alone
 * block: the receiver sleeps in recv (as rtdst's server does, in select);
 * spin:  both sides poll with MSG_DONTWAIT (the best case, a core each).
 */
#include <arpa/inet.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <time.h>
#include <unistd.h>

#define MESSAGE 2048
#define RATE 1024.0

static double now_us(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return t.tv_sec * 1e6 + t.tv_nsec * 1e-3;
}

/* n bytes from s; 0 when the peer has gone */
static int take(int s, char *buf, int n, int flags) {
    int got = 0;
    while (got < n) {
        ssize_t r = recv(s, buf + got, (size_t)(n - got), flags);
        if (r == 0) return 0;
        if (r < 0) continue; /* EAGAIN while spinning */
        got += (int)r;
    }
    return 1;
}

/* a socket bound to a free loopback port (TCP: listening); prints the port; -1 on failure */
static int bound_socket(int udp) {
    struct sockaddr_in a = {0};
    socklen_t len = sizeof a;
    int s = socket(AF_INET, udp ? SOCK_DGRAM : SOCK_STREAM, 0);
    a.sin_family = AF_INET;
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    if (bind(s, (struct sockaddr *)&a, sizeof a) || getsockname(s, (struct sockaddr *)&a, &len))
        return perror("bind"), -1;
    if (!udp) listen(s, 1);
    printf("%d\n", ntohs(a.sin_port));
    fflush(stdout);
    return s;
}

static int serve(int udp, int flags) {
    static char buf[3 * MESSAGE], out[MESSAGE];
    int one = 1, s = bound_socket(udp);
    if (s < 0) return 1;
    if (udp) {
        struct sockaddr_in peer;
        for (;;) {
            socklen_t pl = sizeof peer;
            ssize_t r = recvfrom(s, buf, MESSAGE, flags, (struct sockaddr *)&peer, &pl);
            if (r < 0) continue;
            if (r != MESSAGE) return 0; /* the client's goodbye */
            if (buf[0] == 6) sendto(s, out, MESSAGE, 0, (struct sockaddr *)&peer, pl);
        }
    }
    int c = accept(s, NULL, NULL);
    setsockopt(c, IPPROTO_TCP, TCP_NODELAY, &one, sizeof one);
    while (take(c, buf, 3 * MESSAGE, flags)) send(c, out, MESSAGE, 0);
    return 0;
}

static int simapp(int udp, int flags) {
    static double msg[1 << 16], out[1 << 16];
    int id[11], one = 1;
    struct sockaddr_in peer;
    socklen_t pl = sizeof peer;
    int s = bound_socket(udp);
    if (s < 0) return 1;
    for (;;) { /* one client after another, until killed */
        int c = s, nb;
        if (udp) { /* the one-byte hello and its answer, then the ID datagram */
            char hello;
            if (recvfrom(s, &hello, 1, 0, (struct sockaddr *)&peer, &pl) != 1) continue;
            sendto(s, "b", 1, 0, (struct sockaddr *)&peer, pl);
            if (recv(s, (char *)id, sizeof id, 0) != (ssize_t)sizeof id) continue;
        } else {
            c = accept(s, NULL, NULL);
            setsockopt(c, IPPROTO_TCP, TCP_NODELAY, &one, sizeof one);
            if (!take(c, (char *)id, sizeof id, flags)) {
                close(c);
                continue;
            }
        }
        /* over UDP a longer message would come split in 9126-byte datagrams: not served */
        if (id[10] < 1 || id[10] > (1 << 16) || (udp && 8 * id[10] > 9126))
            return fputs("simapp: dataSize out of range\n", stderr), 1;
        nb = 8 * id[10];
        for (;;) {
            if (udp) {
                if (recv(s, (char *)msg, (size_t)nb, flags) != nb) continue;
            } else if (!take(c, (char *)msg, nb, flags)) {
                break;
            }
            int action = (int)msg[0];
            if (action >= 98) break;
            if (action < 6 || action > 15) continue;
            if (udp) sendto(s, out, (size_t)nb, 0, (struct sockaddr *)&peer, pl);
            else send(c, out, (size_t)nb, 0);
        }
        if (!udp) close(c);
    }
}

static int client(int udp, int flags, int port, int count, const char *path) {
    static char burst[3 * MESSAGE], reply[MESSAGE];
    struct sockaddr_in a = {0};
    int one = 1, s = socket(AF_INET, udp ? SOCK_DGRAM : SOCK_STREAM, 0);
    double *rtt = malloc(sizeof(double) * (size_t)count);
    a.sin_family = AF_INET;
    a.sin_port = htons((unsigned short)port);
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    if (!rtt || connect(s, (struct sockaddr *)&a, sizeof a)) return perror("connect"), 1;
    if (!udp) setsockopt(s, IPPROTO_TCP, TCP_NODELAY, &one, sizeof one);
    burst[2 * MESSAGE] = 6; /* the third message asks for the reply (getDaqResponse) */
    double t0 = now_us() + 2000.0, period = 1e6 / RATE;
    for (int k = 0; k < count; k++) {
        double deadline = t0 + k * period, left = deadline - now_us();
        if (left > 300.0) usleep((useconds_t)(left - 300.0)); /* sleep, then spin 0.3 ms */
        while (now_us() < deadline) {}
        double start = now_us();
        if (udp) {
            for (int i = 0; i < 3; i++) send(s, burst + i * MESSAGE, MESSAGE, 0);
            while (recv(s, reply, MESSAGE, flags) < 0) {}
        } else {
            send(s, burst, 3 * MESSAGE, 0);
            take(s, reply, MESSAGE, flags);
        }
        rtt[k] = now_us() - start;
    }
    if (udp) send(s, "x", 1, 0);
    close(s);
    FILE *f = fopen(path, "wb");
    if (!f || fwrite(rtt, sizeof(double), (size_t)count, f) != (size_t)count) return 1;
    return fclose(f);
}

int main(int argc, char **argv) {
    if (argc < 4) return fputs("usage: see the header of floor_pingpong.c\n", stderr), 2;
    int udp = !strcmp(argv[2], "udp"), flags = strcmp(argv[3], "spin") ? 0 : MSG_DONTWAIT;
    if (!strcmp(argv[1], "server")) return serve(udp, flags);
    if (!strcmp(argv[1], "simapp")) return simapp(udp, flags);
    if (argc < 7) return 2;
    return client(udp, flags, atoi(argv[4]), atoi(argv[5]), argv[6]);
}
