/* Binds the robot-independent controller layer (codegen/c) to arm3r: build it with
 * -DSENSORLESS_ROBOT_HEADER='"arm3r_robot.h"' (written by codegen.generate; do not edit). */
#ifndef ARM3R_ROBOT_H
#define ARM3R_ROBOT_H
#include "arm3r_sizes.h"
#define SENSORLESS_ROBOT_NAME "arm3r"
#define SENSORLESS_LAWS_HEADER "arm3r_laws.h"
#define SENSORLESS_LAW(fn) arm3r_##fn
#define SENSORLESS_N ARM3R_N
#define SENSORLESS_THETA_SIZE ARM3R_THETA_SIZE
#define SENSORLESS_THETA_POSITIVE_INDEX ARM3R_THETA_POSITIVE_INDEX
#define SENSORLESS_IDENT_SIZE ARM3R_IDENT_SIZE
#define SENSORLESS_FRICTION_SIZE ARM3R_FRICTION_SIZE
#define SENSORLESS_SZ_IW ARM3R_SZ_IW
#define SENSORLESS_SZ_W ARM3R_SZ_W
#define SENSORLESS_HAS_IDENTIFY_INTERNAL 1 /* the planar 'internal' contact model */
#define SENSORLESS_HAS_IDENTIFY_POINT 0 /* the contact model at a given point per link */
#define SENSORLESS_STEP_HEADER "arm3r_step.h" /* the fused step, codegen.generate.FUSED_STEP */
#include "arm3r_step_io.h"
#define SENSORLESS_STEP arm3r_step
#define SENSORLESS_HAS_STEP_TIP 1 /* 1: arm3r_step_tip, the fused step of the tip model */
#define SENSORLESS_STEP_TIP arm3r_step_tip
#define SENSORLESS_STEP_IN(x) ARM3R_STEP_IN_##x
#define SENSORLESS_STEP_OUT(x) ARM3R_STEP_OUT_##x
#define SENSORLESS_STEP_SZ_ARG ARM3R_STEP_SZ_ARG
#define SENSORLESS_STEP_SZ_RES ARM3R_STEP_SZ_RES
#define SENSORLESS_STEP_SZ_IW ARM3R_STEP_SZ_IW
#define SENSORLESS_STEP_SZ_W ARM3R_STEP_SZ_W
#endif
#ifndef ARM3R_SCENE_BINDING_H
#define ARM3R_SCENE_BINDING_H
#define SENSORLESS_SCENE_HEADER "arm3r_scene.h" /* symbolic.scene_kinematics */
#define SENSORLESS_SCENE_SZ_ARG 5
#define SENSORLESS_SCENE_SZ_RES 2
#define SENSORLESS_SCENE_SZ_IW 0
#define SENSORLESS_SCENE_SZ_W 16
#endif
