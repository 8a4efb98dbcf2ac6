/* Sizes of the generated panda functions (written by codegen.generate; do not edit). */
#ifndef PANDA_SIZES_H
#define PANDA_SIZES_H
#define PANDA_N 7 /* joints */
#define PANDA_THETA_SIZE 71 /* per link [m, c_x, c_y, c_z, I_xx, I_xy, I_xz, I_yy, I_yz, I_zz], then g0 */
#define PANDA_THETA_POSITIVE_INDEX {0, 10, 20, 30, 40, 50, 60} /* entries of theta that must be > 0 */
#define PANDA_IDENT_SIZE 10 /* link, distance, force_normal, force_tangential, moment, identifiable */
#define PANDA_FRICTION_SIZE 15 /* [b_i (N m s/rad), c_i (N m), v_s (rad/s)] */
#define PANDA_SZ_ARG 10
#define PANDA_SZ_RES 4
#define PANDA_SZ_IW 0
#define PANDA_SZ_W 476
/* Default parameters of panda, from its robot file: kg, m (COM in the link frame), kg m^2 (about the COM), m/s^2. */
#define PANDA_THETA_DEFAULT {4.970684, 0.003875, 0.002081, 0.0, 0.70337, -0.000139, 0.006772, 0.70661, 0.019169, 0.009117, 0.646926, -0.003141, -0.02872, 0.003495, 0.007962, -0.003925, 0.010254, 0.02811, 0.000704, 0.025995, 3.228604, 0.027518, 0.039252, -0.066502, 0.037242, -0.004761, -0.011396, 0.036155, -0.012805, 0.01083, 3.587895, -0.05317, 0.104419, 0.027454, 0.025853, 0.007796, -0.001332, 0.019552, 0.008641, 0.028323, 1.225946, -0.011953, 0.041065, -0.038437, 0.035549, -0.002117, -0.004037, 0.029474, 0.000229, 0.008627, 1.666555, 0.060149, -0.014117, -0.010517, 0.001964, 0.000109, -0.001158, 0.004354, 0.000341, 0.005433, 0.735522, 0.010517, -0.004252, 0.061597, 0.012516, -0.000428, -0.001196, 0.010027, -0.000741, 0.004815, 9.81}
#define PANDA_CONTACT_POINT_SIZE 21 /* 3 x n, m: link k's assumed contact point in its frame */
#define PANDA_CONTACT_POINT_DEFAULT {0.0, 0.0, 0.0, 0.0, -0.316, 0.0, 0.0825, 0.0, 0.0, -0.0825, 0.3839999999999999, -6.162975822039155e-33, 0.0, 0.0, 0.0, 0.088, 0.0, 0.0, 0.0, 1.5407439555097887e-33, 0.10699999999999998} /* each link's tip (the next joint's origin) */
#endif
