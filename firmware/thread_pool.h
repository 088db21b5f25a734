/* The pipeline's executor (pc_parallel): a persistent pool of worker threads, started once
 * (the only allocation: the threads' stacks) and reused by every measurement. */
#ifndef FW_THREAD_POOL_H
#define FW_THREAD_POOL_H

#include <stddef.h>
#include <stdint.h>
#include "pc.h"

/* The machine's online cores (sysconf), 1 to PC_MAX_THREADS. */
uint32_t fw_threads_default(void);

/* Starts the pool for `threads` (1 .. PC_MAX_THREADS; 0: fw_threads_default) threads in all,
 * the caller's included, and points the firmware's workspace at it (threads 1: no pool, the
 * one-thread reference path). Called again with another count, the pool is stopped and
 * restarted. 0, or -errno with err saying which thread could not be started (then one thread). */
int fw_pool_start(uint32_t threads, char *err, size_t err_len);

/* Threads in use since the last fw_pool_start (1 before it). */
uint32_t fw_pool_threads(void);

/* pc_parallel_run: task(arg, part, parts) for every part, the caller running part 0 (and every
 * threads-th after it), worker i part i (and so on); returns when all are done. */
void fw_pool_run(void *ctx, pc_task task, void *arg, uint32_t parts);

/* Joins the workers (tests; the program exits with them parked). */
void fw_pool_stop(void);

#endif
