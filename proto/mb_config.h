/* Every compile-time size and default of the Modbus server, in one place. proto/ knows
 * registers, frames and sockets; the firmware passes in whatever comes from a board or a flag. */
#ifndef MB_CONFIG_H
#define MB_CONFIG_H

#include "pc_config.h"
#include "pc_limits.h"

/* The register map's version: raised whenever an address, a type or a meaning changes. */
#define MB_MAP_VERSION 1
/* "PCAM" in ASCII, at input registers 0-1: a client checks it before trusting the rest. */
#define MB_MAGIC 0x5043414Du

/* Bins the per-bin tables hold; a result with fewer bins leaves the rest NaN / 0. */
#define MB_MAX_BINS PC_MAX_BINS
/* Exposures in a bracket, frames averaged per exposure, at most. */
#define MB_MAX_EXPOSURES PC_EXPOSURES_MAX
#define MB_MAX_FRAMES_AVERAGED PC_FRAMES_AVERAGED_MAX

/* Connections held at once (the run-time limit may be lower, never higher). */
#define MB_MAX_CONNECTIONS 64 /* no suffix: it is printed with STR() */
#define MB_DEFAULT_CONNECTIONS 8u
/* A connection without a request for this long is closed. */
#define MB_DEFAULT_IDLE_TIMEOUT_MS 60000u
/* A request must be complete this long after its first byte (slow senders are cut off). */
#define MB_DEFAULT_BYTE_TIMEOUT_MS 500u
/* Entries of the client address allowlist. */
#define MB_MAX_ALLOW 16u
/* Requests taken from one connection per turn of the loop, so a pipelining client cannot
 * starve the others. */
#define MB_FRAMES_PER_TURN 4u
/* New connections taken per turn of the loop. */
#define MB_ACCEPTS_PER_TURN 16u
/* Log lines per second at most; the rest are counted and reported as suppressed. */
#define MB_LOG_PER_SECOND 20u

/* Modbus sizes (Modbus Application Protocol v1.1b3 and the TCP implementation guide). */
#define MB_TCP_MBAP_BYTES 7u       /* transaction id, protocol id, length, unit id */
#define MB_TCP_ADU_MAX 260u        /* MBAP + 253 bytes of PDU */
#define MB_PDU_MAX 253u
#define MB_RTU_ADU_MAX 256u        /* address + PDU + CRC */
#define MB_MAX_READ_REGS 125u
#define MB_MAX_WRITE_REGS 123u
#define MB_MAX_READ_BITS 2000u

/* RTU: default line settings, and the shortest silence taken as the end of a frame that cannot
 * be framed by its function code (the 3.5-character gap, but never less: USB adapters and
 * pseudo-terminals deliver bytes in bursts). */
#define MB_RTU_DEFAULT_BAUD 19200u
#define MB_RTU_MIN_GAP_MS 20u
/* A lost serial device is opened again this often. */
#define MB_RTU_REOPEN_MS 1000u

/* Identity (Read Device Identification objects 0 and 1; the revision is the firmware's). */
#define MB_ID_VENDOR "phasecam"
#define MB_ID_PRODUCT_CODE "PHASECAM"
#define MB_ID_TEXT_MAX 48u

_Static_assert(MB_MAX_BINS * 2u < 3000u, "a float table must fit in its 3000-register slot");
_Static_assert(MB_MAX_EXPOSURES == 8, "the holding map reserves 16 registers for the bracket");

#endif
