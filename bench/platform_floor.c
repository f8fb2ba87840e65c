/* The exchange with nothing but the exchange: what the platform itself allows.
 *
 * Two processes, as host and bench: the host wakes on a fixed clock (SCHED_FIFO, an absolute
 * clock_nanosleep to a spin window before its deadline, then a spin), drains the feedback that
 * has arrived, sends command k to an interface-local IPv6 multicast group and sleeps again; the
 * bench blocks on its group, drains what is queued and answers the newest command only (an
 * overtaken command stays unanswered, as on the project's bench). No model, no checks, no
 * Python: the floor under any implementation of the exchange on this machine and bus. With
 * `poll` the spin window before each deadline drains the feedback socket (the work of the next
 * exchange begun, and its code kept warm) instead of only reading the clock.
 *
 * Built and driven by bench/platform_floor.py; writes, per exchange k, int64 records
 *   lateness_ns, host_ns (wake to the command sent), age, t_send_ns, t_feedback_ns (0: none)
 * to the file named by its last argument (the two times on CLOCK_REALTIME: the feedback's is the
 * kernel's receive timestamp, so the round trip is not rounded up to the host's next tick).
 */
#define _GNU_SOURCE
#include <arpa/inet.h>
#include <errno.h>
#include <net/if.h>
#include <netinet/in.h>
#include <sched.h>
#include <signal.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

typedef struct {
    int64_t k;          /* command index; READY: the bench has joined; END: the host's end */
    int64_t t_send_ns;  /* CLOCK_REALTIME, the clock of the kernel's receive timestamps */
} frame_t;

enum { READY = -2, END = -1 };

static int64_t clock_ns(clockid_t id) {
    struct timespec ts;
    clock_gettime(id, &ts);
    return (int64_t)ts.tv_sec * 1000000000LL + ts.tv_nsec;
}

static int64_t now_ns(void) { return clock_ns(CLOCK_MONOTONIC); }

/* One frame, non-blocking, with the kernel's receive time (CLOCK_REALTIME); 0: none queued. */
static int recv_stamped(int s, frame_t *f, int64_t *stamp) {
    char control[CMSG_SPACE(sizeof(struct timespec))];
    struct iovec iov = {.iov_base = f, .iov_len = sizeof *f};
    struct msghdr m = {.msg_iov = &iov, .msg_iovlen = 1, .msg_control = control,
                       .msg_controllen = sizeof control};
    if (recvmsg(s, &m, MSG_DONTWAIT) != sizeof *f) return 0;
    *stamp = 0;
    for (struct cmsghdr *c = CMSG_FIRSTHDR(&m); c; c = CMSG_NXTHDR(&m, c))
        if (c->cmsg_level == SOL_SOCKET && c->cmsg_type == SCM_TIMESTAMPNS) {
            struct timespec ts;
            memcpy(&ts, CMSG_DATA(c), sizeof ts);
            *stamp = (int64_t)ts.tv_sec * 1000000000LL + ts.tv_nsec;
        }
    return 1;
}

static void die(const char *what) {
    perror(what);
    exit(2);
}

static void enter_fifo(int priority, int cpu) {
    struct sched_param p = {.sched_priority = priority};
    if (sched_setscheduler(0, SCHED_FIFO, &p) != 0)
        fprintf(stderr, "platform_floor: SCHED_FIFO refused (%s)\n", strerror(errno));
    if (cpu >= 0) {
        cpu_set_t set;
        CPU_ZERO(&set);
        CPU_SET(cpu, &set);
        if (sched_setaffinity(0, sizeof set, &set) != 0) die("sched_setaffinity");
    }
}

/* A socket that receives the group on `port`, and the group's address on `peer_port`. */
static int group_socket(const char *group, unsigned ifindex, int port) {
    int s = socket(AF_INET6, SOCK_DGRAM, 0);
    if (s < 0) die("socket");
    int one = 1;
    setsockopt(s, SOL_SOCKET, SO_REUSEADDR, &one, sizeof one);
    setsockopt(s, IPPROTO_IPV6, IPV6_MULTICAST_IF, &ifindex, sizeof ifindex);
    struct sockaddr_in6 a = {.sin6_family = AF_INET6, .sin6_port = htons(port),
                             .sin6_scope_id = ifindex};
    inet_pton(AF_INET6, group, &a.sin6_addr);
    if (bind(s, (struct sockaddr *)&a, sizeof a) != 0) die("bind");
    struct ipv6_mreq m = {.ipv6mr_interface = ifindex};
    inet_pton(AF_INET6, group, &m.ipv6mr_multiaddr);
    if (setsockopt(s, IPPROTO_IPV6, IPV6_JOIN_GROUP, &m, sizeof m) != 0) die("join");
    return s;
}

static struct sockaddr_in6 group_address(const char *group, unsigned ifindex, int port) {
    struct sockaddr_in6 a = {.sin6_family = AF_INET6, .sin6_port = htons(port),
                             .sin6_scope_id = ifindex};
    inet_pton(AF_INET6, group, &a.sin6_addr);
    return a;
}

/* One queued feedback taken, its kernel receive time noted (the first only); 0: none queued. */
static int take_feedback(int s, int64_t *rec, int64_t n, int64_t *latest) {
    frame_t f;
    int64_t stamp;
    if (!recv_stamped(s, &f, &stamp)) return 0;
    if (f.k >= 0 && f.k < n) {
        if (rec[f.k * 5 + 4] == 0) rec[f.k * 5 + 4] = stamp;
        if (f.k > *latest) *latest = f.k;
    }
    return 1;
}

static void bench(const char *group, unsigned ifindex, int cmd_port, int fb_port, int cpu) {
    enter_fifo(49, cpu);
    int s = group_socket(group, ifindex, cmd_port);
    struct sockaddr_in6 to = group_address(group, ifindex, fb_port);
    frame_t f = {.k = READY}, newest;
    sendto(s, &f, sizeof f, 0, (struct sockaddr *)&to, sizeof to);
    for (;;) {
        ssize_t n = recv(s, &f, sizeof f, 0);
        if (n != sizeof f) continue;
        newest = f;
        while (recv(s, &f, sizeof f, MSG_DONTWAIT) == sizeof f) newest = f;  /* overtaken */
        if (newest.k == END) return;
        sendto(s, &newest, sizeof newest, 0, (struct sockaddr *)&to, sizeof to);
    }
}

int main(int argc, char **argv) {
    if (argc != 11) {
        fprintf(stderr, "usage: %s RATE_HZ SECONDS SPIN_US clock|poll GROUP IFINDEX PORT HOST_CPU"
                        " BENCH_CPU OUT\n", argv[0]);
        return 2;
    }
    const int64_t period = 1000000000LL / atol(argv[1]);
    const int64_t n = (int64_t)(atof(argv[2]) * atol(argv[1]));
    const int64_t spin = atol(argv[3]) * 1000LL;
    /* poll: the spin window drains the feedback socket instead of only reading the clock */
    const int poll = strcmp(argv[4], "poll") == 0;
    const char *group = argv[5];
    const unsigned ifindex = (unsigned)atol(argv[6]);
    const int cmd_port = atoi(argv[7]), fb_port = cmd_port + 1;
    const int host_cpu = atoi(argv[8]), bench_cpu = atoi(argv[9]);

    int host = group_socket(group, ifindex, fb_port);
    int one = 1;
    setsockopt(host, SOL_SOCKET, SO_TIMESTAMPNS, &one, sizeof one);
    pid_t child = fork();
    if (child < 0) die("fork");
    if (child == 0) {
        close(host);
        bench(group, ifindex, cmd_port, fb_port, bench_cpu);
        return 0;
    }
    enter_fifo(50, host_cpu);
    struct sockaddr_in6 to = group_address(group, ifindex, cmd_port);
    int64_t *rec = calloc((size_t)n * 5, sizeof *rec);
    if (!rec) die("calloc");
    frame_t f;
    int64_t stamp;
    for (int tries = 0;; tries++) {  /* until the bench has joined */
        if (recv_stamped(host, &f, &stamp) && f.k == READY) break;
        if (tries > 10000) {
            fprintf(stderr, "platform_floor: the bench did not join in 10 s\n");
            kill(child, SIGKILL);
            return 2;
        }
        usleep(1000);
    }

    int64_t latest = -1, due = now_ns() + 10 * period;
    for (int64_t k = 0; k < n; k++, due += period) {
        int64_t t = now_ns();
        if (due - spin - t > 0) {
            int64_t at = due - spin;
            struct timespec ts = {.tv_sec = at / 1000000000LL, .tv_nsec = at % 1000000000LL};
            clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, NULL);
        }
        while ((t = now_ns()) < due)
            if (poll) take_feedback(host, rec, n, &latest);
        int64_t wake = t;
        while (take_feedback(host, rec, n, &latest)) {}
        f.k = k;
        f.t_send_ns = clock_ns(CLOCK_REALTIME);
        sendto(host, &f, sizeof f, 0, (struct sockaddr *)&to, sizeof to);
        int64_t done = now_ns();
        rec[k * 5 + 0] = wake - due;
        rec[k * 5 + 1] = done - wake;
        rec[k * 5 + 2] = latest < 0 ? -1 : k - latest;
        rec[k * 5 + 3] = f.t_send_ns;
    }
    usleep(20000);  /* the last answers */
    while (take_feedback(host, rec, n, &latest)) {}
    f.k = END;
    sendto(host, &f, sizeof f, 0, (struct sockaddr *)&to, sizeof to);
    int status;
    usleep(100000);
    if (waitpid(child, &status, WNOHANG) == 0) {  /* the end frame lost: end it */
        kill(child, SIGKILL);
        waitpid(child, &status, 0);
    }

    FILE *out = fopen(argv[10], "wb");
    if (!out || fwrite(rec, sizeof *rec, (size_t)n * 5, out) != (size_t)n * 5) die(argv[10]);
    fclose(out);
    return 0;
}
