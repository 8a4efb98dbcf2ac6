/*
 * recording.h - the closed-loop run the target program replays, written as recording.c by
 * codegen.embedded.recording_c: controller parameters, encoder quanta and one row of encoder
 * counts per sample (q_meas[i] = rec_counts[k][i] * rec_quantum[i], rad).
 */
#ifndef RECORDING_H
#define RECORDING_H

#include <stdint.h>

#include "sensorless_controller.h"

extern const sensorless_params rec_params;
extern const casadi_real rec_quantum[SENSORLESS_N]; /* rad per count */
extern const casadi_real rec_Ts;                    /* sample time, s */
extern const int rec_steps;
extern const int32_t rec_counts[][SENSORLESS_N];

#endif
