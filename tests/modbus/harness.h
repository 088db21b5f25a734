/* Test harness for the Modbus suites: starts build/phasecam serve as a process on an ephemeral
 * port (it prints the port it got), talks raw Modbus TCP to it, runs outside clients with a
 * deadline. Header-only (static functions): each suite includes it once. Tests run from the
 * repository top; BUILD may name the build directory. */
#ifndef MODBUS_HARNESS_H
#define MODBUS_HARNESS_H

#include <arpa/inet.h>
#include <errno.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <poll.h>
#include <signal.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/prctl.h>
#include <sys/resource.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/types.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>
#include "testutil.h"

/* every helper may go unused in a suite */
#define MH_FN static __attribute__((unused))

#define MH_SCENE "tests/scenes/hg09_12bit.scene"
#define MH_BOARD "board/sim.conf"

struct mh_server {
    pid_t pid;
    int out_fd;            /* the server's stdout (startup lines) */
    uint16_t port;
    char log[256];         /* its stderr */
    char startup[2048];    /* what it printed on stdout before it was ready */
};

MH_FN uint64_t mh_now_us(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (uint64_t)ts.tv_sec * 1000000u + (uint64_t)ts.tv_nsec / 1000u;
}
MH_FN uint64_t mh_now_ms(void) { return mh_now_us() / 1000u; }
MH_FN void mh_sleep_ms(unsigned ms)
{
    struct timespec ts = {(time_t)(ms / 1000u), (long)(ms % 1000u) * 1000000L};
    while (nanosleep(&ts, &ts) != 0 && errno == EINTR)
        ;
}

MH_FN const char *mh_build(void) { return tu_build_dir(); }

/* In a child just forked by parent: SIGKILL when the forking thread ends (a suite killed or
 * crashed leaves no server behind). The parent may be gone already: then exit now. */
MH_FN void mh_die_with_parent(pid_t parent)
{
    if (prctl(PR_SET_PDEATHSIG, SIGKILL) != 0 || getppid() != parent)
        _exit(126);
}

/* ---- deadlines on the server's work ----
 * A measurement is CPU-bound in the server's worker thread, which runs at nice 10: beside another
 * suite on a shared core (make test runs nproc suites at once) it gets about a tenth of that core,
 * so a wall-clock window that holds on an idle machine fails on a busy one. These deadlines count
 * the server's CPU time instead (user + system, all its threads, /proc/PID/stat): one passes once
 * the running server (the last mh_start_ex'ed, until its mh_stop) has used `ms` of CPU since it
 * was set, or, the guard for a server that hangs without using any, after MH_HANG_FACTOR times
 * `ms` of wall time. With no server running it is `ms` of wall time. */
#define MH_HANG_FACTOR 10u
static pid_t mh_server_pid;

struct mh_deadline {
    pid_t pid;
    uint64_t cpu_end_ms, wall_end_ms;
};

/* CPU time a process has used so far (user + system, all threads) in ms; 0 if unknown. */
MH_FN uint64_t mh_cpu_ms(pid_t pid)
{
    char path[64], buf[1024];
    snprintf(path, sizeof path, "/proc/%ld/stat", (long)pid);
    FILE *f = fopen(path, "r");
    if (!f)
        return 0;
    size_t n = fread(buf, 1, sizeof buf - 1, f);
    fclose(f);
    buf[n] = '\0';
    /* after "pid (comm)": state ppid pgrp session tty tpgid flags minflt cminflt majflt
     * cmajflt utime stime, the last two in clock ticks */
    const char *p = strrchr(buf, ')');
    unsigned long long ut, st;
    long hz = sysconf(_SC_CLK_TCK);
    if (!p || hz <= 0 ||
        sscanf(p + 1, " %*c %*d %*d %*d %*d %*d %*u %*u %*u %*u %*u %llu %llu", &ut, &st) != 2)
        return 0;
    return (ut + st) * 1000u / (unsigned long long)hz;
}

/* ms of pid's CPU time (0: of wall time) */
MH_FN struct mh_deadline mh_deadline_for(pid_t pid, unsigned ms)
{
    struct mh_deadline d = {pid, 0, 0};
    uint64_t now = mh_now_ms();
    if (d.pid) {
        d.cpu_end_ms = mh_cpu_ms(d.pid) + ms;
        d.wall_end_ms = now + (uint64_t)MH_HANG_FACTOR * ms;
    } else {
        d.wall_end_ms = now + ms;
    }
    return d;
}
/* ms of the running server's CPU time */
MH_FN struct mh_deadline mh_deadline_ms(unsigned ms) { return mh_deadline_for(mh_server_pid, ms); }

MH_FN int mh_expired(const struct mh_deadline *d)
{
    if (mh_now_ms() >= d->wall_end_ms)
        return 1;
    return d->pid && mh_cpu_ms(d->pid) >= d->cpu_end_ms;
}

/* The server's stderr so far. */
MH_FN int mh_log_contains(const struct mh_server *s, const char *needle)
{
    FILE *f = fopen(s->log, "r");
    if (!f)
        return 0;
    char line[1024];
    int found = 0;
    while (!found && fgets(line, sizeof line, f))
        found = strstr(line, needle) != NULL;
    fclose(f);
    return found;
}

MH_FN void mh_dump_log(const struct mh_server *s)
{
    FILE *f = fopen(s->log, "r");
    char line[1024];
    if (!f)
        return;
    while (fgets(line, sizeof line, f))
        fprintf(stderr, "  server: %s", line);
    fclose(f);
}

/* Starts `phasecam serve ARGS...` (args NULL-terminated; --listen 127.0.0.1:0 is added unless
 * no_tcp). fill_low_fds: the child occupies descriptors 3..FD_SETSIZE-1 first, so every
 * socket the server opens is at or past FD_SETSIZE. Waits for "modbus tcp on ...:PORT" (and
 * "modbus rtu on" if want_rtu). The server dies with the calling thread (mh_die_with_parent).
 * 0, or -1 with the reason on stderr. */
MH_FN int mh_start_ex(struct mh_server *s, const char *const *args, int no_tcp, int want_rtu,
                       int fill_low_fds)
{
    memset(s, 0, sizeof *s);
    snprintf(s->log, sizeof s->log, "/tmp/phasecam-mb-XXXXXX");
    int lfd = mkstemp(s->log);
    if (lfd < 0)
        return -1;
    int p[2];
    if (pipe(p) < 0)
        return -1;
    char exe[256];
    snprintf(exe, sizeof exe, "%s", tu_phasecam());
    const char *argv[64];
    int n = 0;
    argv[n++] = exe;
    argv[n++] = "serve";
    if (!no_tcp) {
        argv[n++] = "--listen";
        argv[n++] = "127.0.0.1:0";
    }
    for (int i = 0; args && args[i] && n < 62; i++)
        argv[n++] = args[i];
    argv[n] = NULL;
    pid_t parent = getpid(), pid = fork();
    if (pid < 0)
        return -1;
    if (pid == 0) {
        mh_die_with_parent(parent);
        dup2(p[1], 1);
        dup2(lfd, 2);
        close(p[0]);
        close(p[1]);
        close(lfd);
        if (fill_low_fds) {
            struct rlimit rl;
            getrlimit(RLIMIT_NOFILE, &rl);
            rl.rlim_cur = rl.rlim_max;
            setrlimit(RLIMIT_NOFILE, &rl);
            int nul = open("/dev/null", O_RDONLY);
            for (int fd = 3; fd < FD_SETSIZE; fd++)
                if (fd != nul)
                    dup2(nul, fd);
        }
        execv(exe, (char *const *)argv);
        _exit(127);
    }
    close(p[1]);
    close(lfd);
    s->pid = pid;
    s->out_fd = p[0];
    char buf[2048];
    size_t have = 0;
    buf[0] = '\0';
    int got_tcp = no_tcp, got_rtu = !want_rtu;
    mh_server_pid = pid;
    struct mh_deadline end = mh_deadline_ms(20000);
    while (!(got_tcp && got_rtu) && !mh_expired(&end)) {
        struct pollfd pf = {s->out_fd, POLLIN, 0};
        if (poll(&pf, 1, 200) <= 0)
            continue;
        ssize_t r = read(s->out_fd, buf + have, sizeof buf - 1 - have);
        if (r <= 0)
            break;
        have += (size_t)r;
        buf[have] = '\0';
        const char *t = strstr(buf, "modbus tcp on 127.0.0.1:");
        if (t && strchr(t, '\n')) {
            s->port = (uint16_t)atoi(t + strlen("modbus tcp on 127.0.0.1:"));
            got_tcp = 1;
        }
        if (strstr(buf, "modbus rtu on") && strchr(strstr(buf, "modbus rtu on"), '\n'))
            got_rtu = 1;
    }
    memcpy(s->startup, buf, have + 1 < sizeof s->startup ? have + 1 : sizeof s->startup);
    s->startup[sizeof s->startup - 1] = '\0';
    if (!(got_tcp && got_rtu)) {
        fprintf(stderr, "harness: the server did not start; its output:\n%.*s\n", (int)have, buf);
        mh_dump_log(s);
        kill(pid, SIGKILL);
        waitpid(pid, NULL, 0);
        s->pid = mh_server_pid = 0;
        return -1;
    }
    return 0;
}

MH_FN int mh_start(struct mh_server *s, const char *const *args)
{
    return mh_start_ex(s, args, 0, 0, 0);
}

/* Sends sig and waits for the exit: the exit status, 128 + signal if killed by one, -1 if it
 * did not end within 15 s of its CPU time (then it is killed; the worker stops at its next
 * capture). */
MH_FN int mh_stop(struct mh_server *s, int sig)
{
    if (!s->pid)
        return -1;
    kill(s->pid, sig);
    int st = 0;
    struct mh_deadline end = mh_deadline_for(s->pid, 15000);
    pid_t r;
    while ((r = waitpid(s->pid, &st, WNOHANG)) == 0 && !mh_expired(&end))
        mh_sleep_ms(10);
    if (s->pid == mh_server_pid)
        mh_server_pid = 0;
    if (r == 0) {
        kill(s->pid, SIGKILL);
        waitpid(s->pid, &st, 0);
        s->pid = 0;
        close(s->out_fd);
        return -1;
    }
    s->pid = 0;
    close(s->out_fd);
    return WIFEXITED(st) ? WEXITSTATUS(st) : 128 + WTERMSIG(st);
}

MH_FN void mh_cleanup(struct mh_server *s)
{
    if (s->pid)
        mh_stop(s, SIGKILL);
    if (s->log[0])
        unlink(s->log);
}

MH_FN int mh_connect(uint16_t port)
{
    int fd = socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0);
    if (fd < 0)
        return -1;
    struct sockaddr_in a;
    memset(&a, 0, sizeof a);
    a.sin_family = AF_INET;
    a.sin_port = htons(port);
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    if (connect(fd, (struct sockaddr *)&a, sizeof a) < 0) {
        close(fd);
        return -1;
    }
    struct timeval tv = {3, 0};
    setsockopt(fd, SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof tv);
    int one = 1;
    setsockopt(fd, IPPROTO_TCP, TCP_NODELAY, &one, sizeof one);
    return fd;
}

MH_FN int mh_send_all(int fd, const void *p, size_t n)
{
    const uint8_t *b = p;
    while (n) {
        ssize_t w = send(fd, b, n, MSG_NOSIGNAL);
        if (w <= 0)
            return -1;
        b += w;
        n -= (size_t)w;
    }
    return 0;
}

/* Exactly n bytes, or -1 (timeout, closed). */
MH_FN int mh_recv_all(int fd, void *p, size_t n)
{
    uint8_t *b = p;
    while (n) {
        ssize_t r = recv(fd, b, n, 0);
        if (r <= 0)
            return -1;
        b += r;
        n -= (size_t)r;
    }
    return 0;
}

/* One answer: its PDU into rsp (cap bytes), length returned; -1 on timeout or close. */
MH_FN int mh_recv_answer(int fd, uint16_t *tid, uint8_t *unit, uint8_t *rsp, size_t cap)
{
    uint8_t h[7];
    if (mh_recv_all(fd, h, 7))
        return -1;
    size_t len = (size_t)(h[4] << 8 | h[5]);
    if (len < 2 || len - 1 > cap)
        return -1;
    if (mh_recv_all(fd, rsp, len - 1))
        return -1;
    if (tid)
        *tid = (uint16_t)(h[0] << 8 | h[1]);
    if (unit)
        *unit = h[6];
    return (int)(len - 1);
}

/* per thread: suites run clients in threads */
static _Thread_local uint16_t mh_tid;

/* Sends a PDU to unit, returns the answer's PDU length (in rsp) or -1. */
MH_FN int mh_xfer(int fd, uint8_t unit, const uint8_t *pdu, size_t n, uint8_t *rsp, size_t cap)
{
    uint8_t adu[300];
    uint16_t tid = ++mh_tid;
    adu[0] = (uint8_t)(tid >> 8);
    adu[1] = (uint8_t)tid;
    adu[2] = adu[3] = 0;
    adu[4] = (uint8_t)((n + 1) >> 8);
    adu[5] = (uint8_t)(n + 1);
    adu[6] = unit;
    memcpy(adu + 7, pdu, n);
    if (mh_send_all(fd, adu, n + 7))
        return -1;
    uint16_t got;
    int r = mh_recv_answer(fd, &got, NULL, rsp, cap);
    return r >= 0 && got == tid ? r : -1;
}

/* Reads registers (fc 3 or 4): 0, the exception code, or -1. */
MH_FN int mh_read(int fd, uint8_t fc, uint16_t addr, uint16_t n, uint16_t *out)
{
    uint8_t q[5] = {fc, (uint8_t)(addr >> 8), (uint8_t)addr, (uint8_t)(n >> 8), (uint8_t)n};
    uint8_t r[260];
    int len = mh_xfer(fd, 1, q, 5, r, sizeof r);
    if (len < 2)
        return -1;
    if (r[0] == (fc | 0x80))
        return r[1];
    if (r[0] != fc || len != 2 + 2 * n || r[1] != 2 * n)
        return -1;
    for (unsigned i = 0; i < n; i++)
        out[i] = (uint16_t)(r[2 + 2 * i] << 8 | r[3 + 2 * i]);
    return 0;
}

MH_FN int mh_read_bits(int fd, uint16_t addr, uint16_t n, uint8_t *out)
{
    uint8_t q[5] = {2, (uint8_t)(addr >> 8), (uint8_t)addr, (uint8_t)(n >> 8), (uint8_t)n};
    uint8_t r[260];
    int len = mh_xfer(fd, 1, q, 5, r, sizeof r);
    if (len < 2)
        return -1;
    if (r[0] == 0x82)
        return r[1];
    if (r[0] != 2 || len != 2 + (n + 7) / 8)
        return -1;
    for (unsigned i = 0; i < n; i++)
        out[i] = (uint8_t)((r[2 + i / 8] >> (i % 8)) & 1u);
    return 0;
}

/* Writes registers with fc 16: 0, the exception code, or -1. */
MH_FN int mh_write(int fd, uint16_t addr, uint16_t n, const uint16_t *v)
{
    uint8_t q[260] = {0x10, (uint8_t)(addr >> 8), (uint8_t)addr, (uint8_t)(n >> 8), (uint8_t)n,
                      (uint8_t)(2 * n)};
    for (unsigned i = 0; i < n; i++) {
        q[6 + 2 * i] = (uint8_t)(v[i] >> 8);
        q[7 + 2 * i] = (uint8_t)v[i];
    }
    uint8_t r[260];
    int len = mh_xfer(fd, 1, q, 6 + 2 * (size_t)n, r, sizeof r);
    if (len < 2)
        return -1;
    if (r[0] == 0x90)
        return r[1];
    return r[0] == 0x10 && len == 5 ? 0 : -1;
}

MH_FN int mh_write1(int fd, uint16_t addr, uint16_t v) { return mh_write(fd, addr, 1, &v); }

MH_FN float mh_f32(const uint16_t *w)
{
    uint32_t u = (uint32_t)w[0] << 16 | w[1];
    float f;
    memcpy(&f, &u, sizeof f);
    return f;
}

MH_FN void mh_put_f32(float f, uint16_t *w)
{
    uint32_t u;
    memcpy(&u, &f, sizeof u);
    w[0] = (uint16_t)(u >> 16);
    w[1] = (uint16_t)u;
}

/* command + command_seq in one write. */
MH_FN int mh_command(int fd, uint16_t code, uint16_t seq)
{
    uint16_t v[2] = {code, seq};
    return mh_write(fd, 0, 2, v);
}

/* Polls status (input 10) until one of the bits in mask is set; the status, or -1 after
 * timeout_ms (of the server's CPU time: mh_deadline_ms). */
/* Channel ch of a colour result: result_channel (holding 67) set to it, then the channels
 * count and the channel selected (inputs 122-123) into count_sel, its HG g (inputs 106-107).
 * 0, or -1 when a request fails. */
MH_FN int mh_channel_g(int fd, uint16_t ch, uint16_t count_sel[2], double *g)
{
    uint16_t v[2];
    if (mh_write1(fd, 67, ch) != 0 || mh_read(fd, 4, 122, 2, count_sel) != 0 ||
        mh_read(fd, 4, 106, 2, v) != 0)
        return -1;
    *g = mh_f32(v);
    return 0;
}

MH_FN int mh_wait_status(int fd, uint16_t mask, unsigned timeout_ms)
{
    struct mh_deadline end = mh_deadline_ms(timeout_ms);
    while (!mh_expired(&end)) {
        uint16_t st = 0;
        if (mh_read(fd, 4, 10, 1, &st) != 0)
            return -1;
        if (st & mask)
            return st;
        mh_sleep_ms(20);
    }
    return -1;
}

/* Runs argv (a client of the running server) with stdout and stderr into out_path; kills it
 * after timeout_s (mh_deadline_ms: of the server's CPU time, if one runs). Its exit status,
 * or -1. */
MH_FN int mh_run(const char *const *argv, const char *out_path, unsigned timeout_s)
{
    pid_t parent = getpid(), pid = fork();
    if (pid < 0)
        return -1;
    if (pid == 0) {
        mh_die_with_parent(parent);
        int fd = open(out_path, O_WRONLY | O_CREAT | O_TRUNC, 0644);
        if (fd >= 0) {
            dup2(fd, 1);
            dup2(fd, 2);
            close(fd);
        }
        int nul = open("/dev/null", O_RDONLY);
        if (nul >= 0)
            dup2(nul, 0);
        execvp(argv[0], (char *const *)argv);
        _exit(127);
    }
    int st = 0;
    struct mh_deadline end = mh_deadline_ms(1000u * timeout_s);
    pid_t r;
    while ((r = waitpid(pid, &st, WNOHANG)) == 0 && !mh_expired(&end))
        mh_sleep_ms(20);
    if (r == 0) {
        kill(pid, SIGKILL);
        waitpid(pid, &st, 0);
        return -1;
    }
    return WIFEXITED(st) ? WEXITSTATUS(st) : -1;
}

MH_FN void mh_dump_file(const char *path, const char *prefix)
{
    FILE *f = fopen(path, "r");
    char line[1024];
    if (!f)
        return;
    while (fgets(line, sizeof line, f))
        fprintf(stderr, "  %s: %s", prefix, line);
    fclose(f);
}

#endif
