//! Writes valid wire messages (master command, slave state, slave info) into a
//! folder, as the starting corpus of the `wire` fuzz target (README "Fuzzing"):
//!
//! ```text
//! cargo run -p teleop-tests --example fuzz_seeds -- tests/fuzz/corpus/wire
//! ```

use teleop_link::messages::{MasterCommand, SlaveInfo, SlaveState};
use teleop_link::wire::{
    encode_info, encode_master, encode_slave, INFO_LEN, MASTER_LEN, SLAVE_LEN,
};

fn main() -> std::io::Result<()> {
    let dir = std::path::PathBuf::from(
        std::env::args()
            .nth(1)
            .unwrap_or_else(|| "tests/fuzz/corpus/wire".into()),
    );
    std::fs::create_dir_all(&dir)?;
    let pose = nalgebra::IsometryMatrix3::translation(0.45, 0.0, 0.37);
    let m = MasterCommand {
        seq: 7,
        time: 1.25,
        pose,
        twist: teleop_core::Twist::default(),
        elbow: Some(nalgebra::Vector3::new(0.2, 0.1, 0.5)),
        engaged: true,
        enabled: true,
        session: 42,
        energy_in: 0.01,
        passivity: true,
        gains: None,
        remote: 0,
        wave: None,
    };
    let mut b = [0u8; MASTER_LEN];
    encode_master(&m, &mut b);
    std::fs::write(dir.join("master"), b)?;
    let s = SlaveState {
        seq: 9,
        time: 2.5,
        pose,
        twist: teleop_core::Twist::default(),
        wrench: teleop_core::Wrench::default(),
        holding: false,
        fault: 0,
        last_master_seq: 7,
        last_master_time: 1.25,
        last_master_received: 0.0,
        energy_in: 0.02,
        passivity: false,
        session: 5,
        gains_epoch: 0,
        wave: None,
    };
    let mut b = [0u8; SLAVE_LEN];
    encode_slave(&s, &mut b);
    std::fs::write(dir.join("slave"), b)?;
    let i = SlaveInfo {
        stiffness: nalgebra::Vector6::repeat(1000.0),
        damping: nalgebra::Vector6::repeat(100.0),
        inertia: nalgebra::Vector6::repeat(3.0),
        start_pose: pose,
        session: 5,
        shoulder: nalgebra::Vector3::new(0.0, 0.0, 0.333),
        reach: 1.0,
        follow_center: nalgebra::Vector3::new(0.0, 0.0, 0.333),
        follow_radius: 0.7,
        gain_bounds: Default::default(),
    };
    let mut b = [0u8; INFO_LEN];
    encode_info(&i, &mut b);
    std::fs::write(dir.join("info"), b)?;
    println!("wrote 3 seeds to {}", dir.display());
    Ok(())
}
