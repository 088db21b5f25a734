/* The worker pool behind fw_pool_run: one mutex and two condition variables; a run bumps a
 * generation number the parked workers wait on, and waits for the count of workers still busy. */
#include "thread_pool.h"

#include <errno.h>
#include <pthread.h>
#include <stdio.h>
#include <string.h>
#include <unistd.h>
#include "measurement.h"

static pthread_mutex_t lock = PTHREAD_MUTEX_INITIALIZER;
static pthread_mutex_t run_lock = PTHREAD_MUTEX_INITIALIZER; /* one run at a time */
static pthread_cond_t go = PTHREAD_COND_INITIALIZER, done = PTHREAD_COND_INITIALIZER;
static pthread_t workers[PC_MAX_THREADS - 1];
static uint32_t n_workers;   /* started; threads in all: n_workers + 1 */
static uint64_t generation;  /* bumped by each run */
static uint64_t start_generation; /* the generation when the pool (re)started */
static uint32_t busy;        /* workers not yet done with this generation */
static int stopping;
static pc_task run_task;
static void *run_arg;
static uint32_t run_parts;
static pc_parallel parallel; /* the workspace's per-band accumulators */

uint32_t fw_threads_default(void)
{
    long n = sysconf(_SC_NPROCESSORS_ONLN);
    if (n < 1) return 1;
    return n > PC_MAX_THREADS ? PC_MAX_THREADS : (uint32_t)n;
}

static void *worker(void *p)
{
    const uint32_t index = (uint32_t)(uintptr_t)p;
    pthread_mutex_lock(&lock);
    uint64_t seen = start_generation; /* runs begin after the pool has started */
    for (;;) {
        while (!stopping && generation == seen) pthread_cond_wait(&go, &lock);
        if (stopping) break;
        seen = generation;
        const pc_task task = run_task;
        void *const arg = run_arg;
        const uint32_t parts = run_parts, stride = n_workers + 1;
        pthread_mutex_unlock(&lock);
        for (uint32_t part = index; part < parts; part += stride) task(arg, part, parts);
        pthread_mutex_lock(&lock);
        if (--busy == 0) pthread_cond_signal(&done);
    }
    pthread_mutex_unlock(&lock);
    return NULL;
}

void fw_pool_run(void *ctx, pc_task task, void *arg, uint32_t parts)
{
    (void)ctx;
    pthread_mutex_lock(&run_lock);
    pthread_mutex_lock(&lock);
    const uint32_t stride = n_workers + 1;
    run_task = task;
    run_arg = arg;
    run_parts = parts;
    busy = n_workers;
    generation++;
    pthread_cond_broadcast(&go);
    pthread_mutex_unlock(&lock);
    for (uint32_t part = 0; part < parts; part += stride) task(arg, part, parts);
    pthread_mutex_lock(&lock);
    while (busy > 0) pthread_cond_wait(&done, &lock);
    pthread_mutex_unlock(&lock);
    pthread_mutex_unlock(&run_lock);
}

void fw_pool_stop(void)
{
    pthread_mutex_lock(&run_lock);
    pthread_mutex_lock(&lock);
    stopping = 1;
    pthread_cond_broadcast(&go);
    pthread_mutex_unlock(&lock);
    for (uint32_t i = 0; i < n_workers; i++) pthread_join(workers[i], NULL);
    pthread_mutex_lock(&lock);
    n_workers = 0;
    stopping = 0;
    pthread_mutex_unlock(&lock);
    fw_workspace()->parallel = NULL;
    pthread_mutex_unlock(&run_lock);
}

uint32_t fw_pool_threads(void) { return fw_workspace()->parallel ? parallel.threads : 1; }

int fw_pool_start(uint32_t threads, char *err, size_t err_len)
{
    if (threads == 0) threads = fw_threads_default();
    if (threads > PC_MAX_THREADS) threads = PC_MAX_THREADS;
    if (fw_workspace()->parallel && parallel.threads == threads) return 0;
    fw_pool_stop();
    if (threads < 2) return 0;
    pthread_mutex_lock(&lock);
    start_generation = generation;
    pthread_mutex_unlock(&lock);
    for (uint32_t i = 0; i < threads - 1; i++) {
        int rc = pthread_create(&workers[i], NULL, worker, (void *)(uintptr_t)(i + 1));
        if (rc) {
            pthread_mutex_lock(&lock);
            n_workers = i;
            pthread_mutex_unlock(&lock);
            fw_pool_stop();
            snprintf(err, err_len, "cannot start worker thread %u of %u: %s", i + 1, threads - 1,
                     strerror(rc));
            return -rc;
        }
        pthread_mutex_lock(&lock);
        n_workers = i + 1;
        pthread_mutex_unlock(&lock);
    }
    parallel.run = fw_pool_run;
    parallel.ctx = NULL;
    parallel.threads = threads;
    fw_workspace()->parallel = &parallel;
    return 0;
}
