/* Binds the robot-independent controller layer (codegen/c) to arm2r: build it with
 * -DSENSORLESS_ROBOT_HEADER='"arm2r_robot.h"' (written by codegen.generate; do not edit). */
#ifndef ARM2R_ROBOT_H
#define ARM2R_ROBOT_H
#include "arm2r_sizes.h"
#define SENSORLESS_ROBOT_NAME "arm2r"
#define SENSORLESS_LAWS_HEADER "arm2r_laws.h"
#define SENSORLESS_LAW(fn) arm2r_##fn
#define SENSORLESS_N ARM2R_N
#define SENSORLESS_THETA_SIZE ARM2R_THETA_SIZE
#define SENSORLESS_THETA_POSITIVE_INDEX ARM2R_THETA_POSITIVE_INDEX
#define SENSORLESS_IDENT_SIZE ARM2R_IDENT_SIZE
#define SENSORLESS_FRICTION_SIZE ARM2R_FRICTION_SIZE
#define SENSORLESS_SZ_IW ARM2R_SZ_IW
#define SENSORLESS_SZ_W ARM2R_SZ_W
#define SENSORLESS_HAS_IDENTIFY_INTERNAL 1 /* the planar 'internal' contact model */
#define SENSORLESS_HAS_IDENTIFY_POINT 0 /* the contact model at a given point per link */
#define SENSORLESS_STEP_HEADER "arm2r_step.h" /* the fused step, codegen.generate.FUSED_STEP */
#include "arm2r_step_io.h"
#define SENSORLESS_STEP arm2r_step
#define SENSORLESS_HAS_STEP_TIP 1 /* 1: arm2r_step_tip, the fused step of the tip model */
#define SENSORLESS_STEP_TIP arm2r_step_tip
#define SENSORLESS_STEP_IN(x) ARM2R_STEP_IN_##x
#define SENSORLESS_STEP_OUT(x) ARM2R_STEP_OUT_##x
#define SENSORLESS_STEP_SZ_ARG ARM2R_STEP_SZ_ARG
#define SENSORLESS_STEP_SZ_RES ARM2R_STEP_SZ_RES
#define SENSORLESS_STEP_SZ_IW ARM2R_STEP_SZ_IW
#define SENSORLESS_STEP_SZ_W ARM2R_STEP_SZ_W
#endif
#ifndef ARM2R_SCENE_BINDING_H
#define ARM2R_SCENE_BINDING_H
#define SENSORLESS_SCENE_HEADER "arm2r_scene.h" /* symbolic.scene_kinematics */
#define SENSORLESS_SCENE_SZ_ARG 5
#define SENSORLESS_SCENE_SZ_RES 2
#define SENSORLESS_SCENE_SZ_IW 0
#define SENSORLESS_SCENE_SZ_W 12
#endif
