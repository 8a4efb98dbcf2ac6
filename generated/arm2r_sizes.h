/* Sizes of the generated arm2r functions (written by codegen.generate; do not edit). */
#ifndef ARM2R_SIZES_H
#define ARM2R_SIZES_H
#define ARM2R_N 2 /* joints */
#define ARM2R_THETA_SIZE 9 /* [m_i, l_i, I_i, h_i, g0] */
#define ARM2R_THETA_POSITIVE_INDEX {0, 1, 2, 3, 4, 5} /* entries of theta that must be > 0 */
#define ARM2R_IDENT_SIZE 6 /* link, distance, force_normal, force_tangential, moment, identifiable */
#define ARM2R_FRICTION_SIZE 5 /* [b_i (N m s/rad), c_i (N m), v_s (rad/s)] */
#define ARM2R_SZ_ARG 10
#define ARM2R_SZ_RES 4
#define ARM2R_SZ_IW 0
#define ARM2R_SZ_W 29
/* Default parameters of arm2r, from its robot file: kg, m, kg m^2, m, m/s^2. */
#define ARM2R_THETA_DEFAULT {0.193, 0.073, 0.1492, 0.381, 0.0015, 0.0001949, 0.1032, 0.084, 9.81}
#endif
