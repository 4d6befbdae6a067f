//! States shared by the theory and DSMC tests.

use granmix::theory::{Driving, Kinetic};

/// t23: three species at φ = 0.2 (white noise); h3: three at φ = 0.05 (HCS); w200: m1/m3 = 1/200
/// (white noise). Found by scripts/random_physics.py and a random search of `granmix theory`
/// in the fifty-third session: the relaxation alone stalled on 94 of 2000 random solves of
/// two to four species (HCS and white noise alike), and Newton from equal temperatures failed
/// on w200's Maxwellian state.
pub fn stalled_states() -> [(&'static str, Kinetic, Driving); 3] {
    let t23 = Kinetic::new(
        vec![4.0, 1.0, 0.5],
        vec![1.2, 1.5, 2.0],
        &[244.0, 960.0, 795.0],
        0.2,
        vec![0.91, 0.88, 1.0, 0.88, 0.91, 0.93, 1.0, 0.93, 0.97],
    );
    let h3 = Kinetic::new(
        vec![2.0, 20.0, 0.5],
        vec![1.2, 1.2, 3.0],
        &[529.0, 808.0, 662.0],
        0.05,
        vec![0.9, 0.86, 0.91, 0.86, 1.0, 0.63, 0.91, 0.63, 0.6],
    );
    let w200 = Kinetic::new(
        vec![0.1, 0.1, 20.0],
        vec![1.5, 3.0, 1.5],
        &[1071.0, 847.0, 80.0],
        0.05,
        vec![0.75, 0.64, 0.78, 0.64, 0.88, 0.78, 0.78, 0.78, 0.73],
    );
    [
        ("t23", t23, Driving::Stochastic),
        ("h3", h3, Driving::Hcs),
        ("w200", w200, Driving::Stochastic),
    ]
}
