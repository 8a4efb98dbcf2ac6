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
#define SENSORLESS_HAS_IDENTIFY_POINT 1 /* the contact model at a given point per link */
#define SENSORLESS_CONTACT_POINT_SIZE PANDA_CONTACT_POINT_SIZE
#define SENSORLESS_CONTACT_POINT_DEFAULT PANDA_CONTACT_POINT_DEFAULT
#define SENSORLESS_STEP_HEADER "panda_step.h" /* the fused step, codegen.generate.FUSED_STEP */
#include "panda_step_io.h"
#define SENSORLESS_STEP panda_step
#define SENSORLESS_HAS_STEP_TIP 0 /* 1: panda_step_tip, the fused step of the tip model */
#define SENSORLESS_STEP_IN(x) PANDA_STEP_IN_##x
#define SENSORLESS_STEP_OUT(x) PANDA_STEP_OUT_##x
#define SENSORLESS_STEP_SZ_ARG PANDA_STEP_SZ_ARG
#define SENSORLESS_STEP_SZ_RES PANDA_STEP_SZ_RES
#define SENSORLESS_STEP_SZ_IW PANDA_STEP_SZ_IW
#define SENSORLESS_STEP_SZ_W PANDA_STEP_SZ_W
#endif
#ifndef PANDA_SCENE_BINDING_H
#define PANDA_SCENE_BINDING_H
#define SENSORLESS_SCENE_HEADER "panda_scene.h" /* symbolic.scene_kinematics */
#define SENSORLESS_SCENE_SZ_ARG 5
#define SENSORLESS_SCENE_SZ_RES 2
#define SENSORLESS_SCENE_SZ_IW 0
#define SENSORLESS_SCENE_SZ_W 64
#endif
