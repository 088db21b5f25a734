/* The fatal-signal guard of the lights (light_guard.h). */
#include "light_guard.h"

#include <errno.h>
#include <signal.h>
#include <stddef.h>
#include <string.h>

static const int guarded_signals[] = {SIGINT,  SIGTERM, SIGHUP, SIGQUIT, SIGABRT,
                                     SIGSEGV, SIGBUS,  SIGFPE, SIGILL};
#define NGUARDED (sizeof guarded_signals / sizeof guarded_signals[0])
#define MAX_LIGHTS 4
static struct sigaction saved_action[NGUARDED];
static volatile sig_atomic_t guarded[NGUARDED];
static hal_light_off_fn volatile off_fns[MAX_LIGHTS];

static void on_fatal_signal(int sig)
{
    int e = errno;
    for (size_t i = 0; i < MAX_LIGHTS; i++)
        if (off_fns[i])
            off_fns[i]();
    for (size_t i = 0; i < NGUARDED; i++)
        if (guarded_signals[i] == sig && guarded[i]) {
            sigaction(sig, &saved_action[i], NULL);
            guarded[i] = 0;
        }
    errno = e;
    /* delivered on return, with the action the process had before; a fault (SIGSEGV, SIGBUS,
     * SIGFPE, SIGILL) from an instruction also recurs when the instruction runs again */
    raise(sig);
}

static void guard_signals(void)
{
    for (size_t i = 0; i < NGUARDED; i++) {
        struct sigaction now;
        if (guarded[i] || sigaction(guarded_signals[i], NULL, &now) != 0 ||
            (now.sa_flags & SA_SIGINFO) || now.sa_handler != SIG_DFL)
            continue; /* ours already, or ignored or handled by the program: left alone */
        struct sigaction sa;
        memset(&sa, 0, sizeof sa);
        sa.sa_handler = on_fatal_signal;
        sigfillset(&sa.sa_mask);
        if (sigaction(guarded_signals[i], &sa, &saved_action[i]) == 0)
            guarded[i] = 1;
    }
}

static void unguard_signals(void)
{
    for (size_t i = 0; i < NGUARDED; i++) {
        if (!guarded[i])
            continue;
        struct sigaction now;
        /* put the old action back only where ours is still the one installed */
        if (sigaction(guarded_signals[i], NULL, &now) == 0 && !(now.sa_flags & SA_SIGINFO) &&
            now.sa_handler == on_fatal_signal)
            sigaction(guarded_signals[i], &saved_action[i], NULL);
        guarded[i] = 0;
    }
}

void hal_light_guard(hal_light_off_fn off)
{
    size_t free_slot = MAX_LIGHTS;
    for (size_t i = 0; i < MAX_LIGHTS; i++) {
        if (off_fns[i] == off)
            return guard_signals();
        if (!off_fns[i] && free_slot == MAX_LIGHTS)
            free_slot = i;
    }
    if (free_slot < MAX_LIGHTS)
        off_fns[free_slot] = off;
    guard_signals();
}

void hal_light_unguard(hal_light_off_fn off)
{
    int left = 0;
    for (size_t i = 0; i < MAX_LIGHTS; i++) {
        if (off_fns[i] == off)
            off_fns[i] = NULL;
        left |= off_fns[i] != NULL;
    }
    if (!left)
        unguard_signals();
}
