//! A sensor mount for the publishing tests: 4 m up, pitched 6 and rolled -2 degrees, from the
//! IMU and the ground plane, with confidence numbers every field of which is non-zero.

use livehps::perception::mount::{Mount, MountConfidence, MountSource};

pub fn tilted() -> Mount {
    Mount::new(
        4.0,
        6.0,
        -2.0,
        MountSource::ImuGround,
        MountConfidence {
            confident: true,
            ground_candidates: 1500,
            ground_inliers: 1234,
            ground_rms_m: 0.012,
            imu_samples: 400,
            imu_ground_deg: 0.25,
        },
    )
}
