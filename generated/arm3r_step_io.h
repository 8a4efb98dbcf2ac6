/* Argument indices and sizes of arm3r_step (written by codegen.generate; do not edit). */
#ifndef ARM3R_STEP_IO_H
#define ARM3R_STEP_IO_H
#define ARM3R_STEP_IN_q 0
#define ARM3R_STEP_IN_q_hat 1
#define ARM3R_STEP_IN_v_hat 2
#define ARM3R_STEP_IN_tau_prev 3
#define ARM3R_STEP_IN_r_prev 4
#define ARM3R_STEP_IN_omega 5
#define ARM3R_STEP_IN_Ts 6
#define ARM3R_STEP_IN_theta 7
#define ARM3R_STEP_IN_v_given 8
#define ARM3R_STEP_IN_observe 9
#define ARM3R_STEP_IN_tau 10
#define ARM3R_STEP_IN_threshold0 11
#define ARM3R_STEP_IN_coef_velocity 12
#define ARM3R_STEP_IN_coef_torque 13
#define ARM3R_STEP_IN_dynamic 14
#define ARM3R_STEP_IN_integral 15
#define ARM3R_STEP_IN_K 16
#define ARM3R_STEP_IN_q_d 17
#define ARM3R_STEP_IN_dq_d 18
#define ARM3R_STEP_IN_ddq_d 19
#define ARM3R_STEP_IN_Kp 20
#define ARM3R_STEP_IN_Kd 21
#define ARM3R_STEP_IN_s_d 22
#define ARM3R_STEP_IN_ds_d 23
#define ARM3R_STEP_IN_f_d 24
#define ARM3R_STEP_IN_xi 25
#define ARM3R_STEP_IN_gains 26
#define ARM3R_STEP_OUT_velocity_estimate_q_hat_next 0
#define ARM3R_STEP_OUT_velocity_estimate_v 1
#define ARM3R_STEP_OUT_collision_threshold_threshold 2
#define ARM3R_STEP_OUT_residual_step_integral_next 3
#define ARM3R_STEP_OUT_residual_step_r 4
#define ARM3R_STEP_OUT_isolated_link_link 5
#define ARM3R_STEP_OUT_computed_torque_tau 6
#define ARM3R_STEP_OUT_hybrid_torque_tau 7
#define ARM3R_STEP_OUT_hybrid_torque_s 8
#define ARM3R_STEP_OUT_hybrid_torque_f 9
#define ARM3R_STEP_OUT_hybrid_torque_xi_next 10
#define ARM3R_STEP_OUT_identify_estimate 11
#define ARM3R_STEP_SZ_ARG 27
#define ARM3R_STEP_SZ_RES 12
#define ARM3R_STEP_SZ_IW 0
#define ARM3R_STEP_SZ_W 64
#endif
