/* Minimal host program for the exported filters (workbench export --target c --out DIR).
 *
 *   workbench export --target c --out gen
 *   cc -std=c99 -Wall -Wextra -Werror -Igen minimal.c gen/workbench_filters.c -lm -o minimal
 *   ./minimal
 *
 * Feeds 60 s of a sensor at rest, tilted 10 deg about x (body FRD: f = -g (0, sin 10, cos 10)),
 * with a level first sample, and one GNSS channel with a constant 3 m position error; prints
 * roll/pitch from down and the level-2 estimate. */
#include <math.h>
#include <stdio.h>

#include "workbench_filters.h"

int main(void)
{
    const double g = 9.80665, roll_true = 10.0 * 3.14159265358979323846 / 180.0;
    wb_level1_t att;
    wb_level2_t north;
    wb_real gyro[3] = {0, 0, 0}, accel[3], down[3], est[3];
    long k, n = (long)(60.0 * WB_LEVEL1_RATE_HZ);
    long per_fix = (long)(WB_LEVEL1_RATE_HZ / WB_LEVEL2_RATE_HZ);
    wb_level1_init(&att);
    wb_level2_init(&north);
    est[0] = est[1] = est[2] = 0;
    for (k = 0; k < n; k++) {
        double r = k == 0 ? 0.0 : roll_true;
        accel[0] = 0;
        accel[1] = (wb_real)(-g * sin(r));
        accel[2] = (wb_real)(-g * cos(r));
        wb_level1_step(&att, gyro, accel, down);           /* every IMU sample */
        if (k % per_fix == 0) {
            wb_level2_step(&north, (wb_real)3.0, (wb_real)0.0, 1, est);  /* every GNSS fix */
        }
    }
    printf("roll %.4f deg, pitch %.4f deg\n",
           atan2((double)down[1], (double)down[2]) * 180.0 / 3.14159265358979323846,
           atan2(-(double)down[0], sqrt((double)(down[1] * down[1] + down[2] * down[2])))
               * 180.0 / 3.14159265358979323846);
    printf("level 2: dX %.4f m, dV %.4f m/s, da %.5f m/s^2\n", (double)est[0], (double)est[1],
           (double)est[2]);
    return 0;
}
