/* Sizes of the generated arm3r functions (written by codegen.generate; do not edit). */
#ifndef ARM3R_SIZES_H
#define ARM3R_SIZES_H
#define ARM3R_N 3 /* joints */
#define ARM3R_THETA_SIZE 13 /* [m_i, l_i, I_i, h_i, g0] */
#define ARM3R_THETA_POSITIVE_INDEX {0, 1, 2, 3, 4, 5, 6, 7, 8} /* entries of theta that must be > 0 */
#define ARM3R_IDENT_SIZE 6 /* link, distance, force_normal, force_tangential, moment, identifiable */
#define ARM3R_FRICTION_SIZE 7 /* [b_i (N m s/rad), c_i (N m), v_s (rad/s)] */
#define ARM3R_SZ_ARG 10
#define ARM3R_SZ_RES 4
#define ARM3R_SZ_IW 0
#define ARM3R_SZ_W 58
/* Default parameters of arm3r, from its robot file: kg, m, kg m^2, m, m/s^2. */
#define ARM3R_THETA_DEFAULT {0.6, 0.4, 0.2, 0.3, 0.25, 0.15, 0.0045, 0.0020833333333333333, 0.000375, 0.15, 0.125, 0.075, 9.81}
#endif
