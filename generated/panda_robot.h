/* Binds the robot-independent controller layer (codegen/c) to panda: build it with
 * -DSENSORLESS_ROBOT_HEADER='"panda_robot.h"' (written by codegen.generate; do not edit). */
#ifndef PANDA_ROBOT_H
#define PANDA_ROBOT_H
#include "panda_sizes.h"
#define SENSORLESS_ROBOT_NAME "panda"
#define SENSORLESS_LAWS_HEADER "panda_laws.h"
#define SENSORLESS_LAW(fn) panda_##fn
#define SENSORLESS_N PANDA_N
#define SENSORLESS_THETA_SIZE PANDA_THETA_SIZE
#define SENSORLESS_THETA_POSITIVE_INDEX PANDA_THETA_POSITIVE_INDEX
#define SENSORLESS_IDENT_SIZE PANDA_IDENT_SIZE
#define SENSORLESS_FRICTION_SIZE PANDA_FRICTION_SIZE
#define SENSORLESS_SZ_IW PANDA_SZ_IW
#define SENSORLESS_SZ_W PANDA_SZ_W
#define SENSORLESS_HAS_IDENTIFY_INTERNAL 0 /* the planar 'internal' contact model */
#endif
