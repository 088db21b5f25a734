/* phasecam light-latency: how long after a switch of the light the camera sees it (a
 * projector's processing, a slow LED driver), to put in the board's light_settle_us. */
#ifndef LIGHT_LATENCY_H
#define LIGHT_LATENCY_H

#include <stdio.h>

extern const char fw_light_latency_usage[];
/* n arguments after the command name. The exit status (0, 1 device, 2 usage or input). */
int fw_cmd_light_latency(int n, char *const *rest, FILE *out, FILE *errs);

#endif
