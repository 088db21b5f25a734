/* Lights off when a signal ends the process. A released GPIO line keeps its level and a DRM
 * card left showing the lit buffer keeps showing it, so while a light is open the signals that
 * end a process by default (SIGINT, SIGTERM, SIGHUP, SIGQUIT, SIGABRT and the faults SIGSEGV,
 * SIGBUS, SIGFPE, SIGILL) first call its off function, then end the process as they would have.
 * A signal the program ignores or handles (serve's) is left alone: that handler closes the light.
 * off must be async-signal-safe (ioctls). */
#ifndef HAL_LIGHT_GUARD_H
#define HAL_LIGHT_GUARD_H

typedef void (*hal_light_off_fn)(void);

/* At open: off runs on those signals until hal_light_unguard(off). At most 4 at once. */
void hal_light_guard(hal_light_off_fn off);
/* At close: off no longer runs; with none left, the process's own actions are put back. */
void hal_light_unguard(hal_light_off_fn off);

#endif
