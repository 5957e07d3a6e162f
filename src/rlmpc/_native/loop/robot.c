/* The exact slipping robot (robot.h). */
#include "robot.h"

#include <math.h>

#ifndef M_PI
#define M_PI 3.14159265358979323846
#endif

/* NumPy's sinc(x) = sin(pi x) / (pi x), with its 1e-20 for x = 0. */
static double sinc(double x) {
    const double y = M_PI * (x == 0.0 ? 1.0e-20 : x);
    return sin(y) / y;
}

/* NumPy's float remainder: the sign of the divisor (b > 0 here). */
static double remainder_of(double a, double b) {
    double mod = fmod(a, b);
    if (mod != 0.0) {
        if ((b < 0.0) != (mod < 0.0)) mod += b;
    } else {
        mod = copysign(0.0, b);
    }
    return mod;
}

void rlmpc_robot_step(const rlmpc_robot *robot, const double pose[3], const double w[2],
                      const double slip[2], double next[3]) {
    const double left = (1.0 - slip[0]) * robot->wheel_radius * w[0];
    const double right = (1.0 - slip[1]) * robot->wheel_radius * w[1];
    const double v = 0.5 * (left + right), omega = (right - left) / robot->track_width;
    const double turn = omega * robot->ts;
    const double chord = v * robot->ts * sinc(turn / (2.0 * M_PI));
    const double mid = pose[2] + 0.5 * turn;
    next[0] = pose[0] + chord * cos(mid);
    next[1] = pose[1] + chord * sin(mid);
    next[2] = pose[2] + turn;
}

void rlmpc_tracking_error(const double pose[3], const double reference[3], double e[3]) {
    const double c = cos(pose[2]), s = sin(pose[2]);
    const double dx = reference[0] - pose[0], dy = reference[1] - pose[1];
    e[0] = c * dx + s * dy;
    e[1] = -s * dx + c * dy;
    e[2] = remainder_of(reference[2] - pose[2] + M_PI, 2.0 * M_PI) - M_PI;
}
