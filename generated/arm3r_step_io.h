/* Argument indices and sizes of arm3r_step (written by codegen.generate; do not edit). */
#ifndef ARM3R_STEP_IO_H
#define ARM3R_STEP_IO_H
#define ARM3R_STEP_IN_q 0
#define ARM3R_STEP_IN_v 1
#define ARM3R_STEP_IN_tau_prev 2
#define ARM3R_STEP_IN_r_prev 3
#define ARM3R_STEP_IN_integral 4
#define ARM3R_STEP_IN_K 5
#define ARM3R_STEP_IN_Ts 6
#define ARM3R_STEP_IN_theta 7
#define ARM3R_STEP_IN_threshold 8
#define ARM3R_STEP_IN_q_d 9
#define ARM3R_STEP_IN_dq_d 10
#define ARM3R_STEP_IN_ddq_d 11
#define ARM3R_STEP_IN_Kp 12
#define ARM3R_STEP_IN_Kd 13
#define ARM3R_STEP_IN_s_d 14
#define ARM3R_STEP_IN_ds_d 15
#define ARM3R_STEP_IN_f_d 16
#define ARM3R_STEP_IN_xi 17
#define ARM3R_STEP_IN_gains 18
#define ARM3R_STEP_OUT_residual_step_integral_next 0
#define ARM3R_STEP_OUT_residual_step_r 1
#define ARM3R_STEP_OUT_isolated_link_link 2
#define ARM3R_STEP_OUT_computed_torque_tau 3
#define ARM3R_STEP_OUT_hybrid_torque_tau 4
#define ARM3R_STEP_OUT_hybrid_torque_s 5
#define ARM3R_STEP_OUT_hybrid_torque_f 6
#define ARM3R_STEP_OUT_hybrid_torque_xi_next 7
#define ARM3R_STEP_OUT_identify_estimate 8
#define ARM3R_STEP_SZ_ARG 19
#define ARM3R_STEP_SZ_RES 9
#define ARM3R_STEP_SZ_IW 0
#define ARM3R_STEP_SZ_W 51
#endif
