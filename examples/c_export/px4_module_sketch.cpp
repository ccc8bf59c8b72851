// Sketch of a PX4 module running the exported estimators (not built by the workbench).
//
//   workbench export --target c --out src/modules/wb_attitude/gen --precision float
//
// Where and at what rate:
//   * wb_level1_step once per sensor_combined message.  sensor_combined is body FRD, gyro in
//     rad/s and accelerometer specific force in m/s^2 (at rest (0, 0, -g)), published at
//     IMU_INTEG_RATE: set that parameter to the export rate (WB_LEVEL1_RATE_HZ, the
//     scenario's imu.rate_hz unless --rate-hz was given) -- the coefficients are designed
//     for that sample period and are wrong at any other.
//   * wb_level2_step once per GNSS fix per horizontal channel (north, east), at
//     WB_LEVEL2_RATE_HZ, with Z1 = X_INS - X_GNSS and Z2 = V_INS - V_GNSS of that channel.
// float precision (Cortex-M4F/M7 single-precision FPU): the float32 forms are compiled in.
#include <px4_platform_common/module.h>
#include <px4_platform_common/px4_work_queue/ScheduledWorkItem.hpp>
#include <uORB/Publication.hpp>
#include <uORB/SubscriptionCallback.hpp>
#include <uORB/topics/sensor_combined.h>
#include <uORB/topics/vehicle_attitude.h>

#include <cmath>

extern "C" {
#include "gen/workbench_filters.h"
}

class WbAttitude : public ModuleBase<WbAttitude>, public px4::WorkItem
{
public:
	WbAttitude() : px4::WorkItem(MODULE_NAME, px4::wq_configurations::nav_and_controllers)
	{
		wb_level1_init(&_level1);
		// optional: a start-up rest gyro bias (rad/s), as replay does:
		// _level1.bias[0] = ...; _level1.bias[1] = ...; _level1.bias[2] = ...;
	}

	bool init() { return _imu_sub.registerCallback(); }

private:
	void Run() override
	{
		sensor_combined_s imu;

		while (_imu_sub.update(&imu)) {
			// one call per IMU sample at WB_LEVEL1_RATE_HZ
			const wb_real gyro[3] {imu.gyro_rad[0], imu.gyro_rad[1], imu.gyro_rad[2]};
			const wb_real accel[3] {imu.accelerometer_m_s2[0], imu.accelerometer_m_s2[1],
						imu.accelerometer_m_s2[2]};
			wb_real down[3];
			wb_level1_step(&_level1, gyro, accel, down);

			const float roll = atan2f(down[1], down[2]);
			const float pitch = atan2f(-down[0], sqrtf(down[1] * down[1] + down[2] * down[2]));
			(void)roll; (void)pitch;   // publish, log or compare with EKF2 here
		}
	}

	uORB::SubscriptionCallbackWorkItem _imu_sub{this, ORB_ID(sensor_combined)};
	wb_level1_t _level1{};
};
