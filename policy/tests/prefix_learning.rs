//! Training-time real-time chunking on the two-mode distribution (`common::two_modes`).

mod common;

use common::two_modes::*;
use policy::prefix::Prefix;
use policy::rng;
use policy::sampler::{sample_consistency, sample_heun, InitialNoise};
use policy::schedule::karras::Edm;

/// Training-time real-time chunking: in the ambiguous context either mode is right, and the running
/// chunk's leading rows say which one the robot is in. A prefix-conditioned teacher and its student must
/// continue the given mode (where an unconditioned sampler picks either, the switch a jerk) and hand the
/// given rows back unchanged.
#[test]
fn a_prefix_conditioned_teacher_and_student_continue_the_given_mode() {
    let given_rows = 2;
    let teacher = train_teacher_given(600, 3, given_rows);
    let n = 128;
    let ambiguous = context_obs(2, n);
    let free = points(
        &sample_heun(
            &teacher.net,
            &Edm::default(),
            &ambiguous,
            &sample_cfg(InitialNoise::SigmaMax),
            None,
            &mut rng::seeded(5),
        )
        .unwrap(),
    );
    let (shares, _) = mode_shares(&free);
    assert!(
        shares.iter().all(|s| (0.25..=0.75).contains(s)),
        "no prefix, both modes: {shares:?}"
    );

    // The student, distilled as `policy distill` does with a prefix teacher.
    let edm = Edm {
        bins: 18,
        ..Edm::default()
    };
    let (student, _) = distill_student(&teacher, edm, given_rows, 200);

    for mode in 0..2 {
        // Chunks of the named mode: their first rows are the prefix.
        let running = data_for(&mut rng::seeded(40 + mode as u64), &vec![mode; n]).0;
        let prefix = Prefix::leading(&running, &vec![given_rows; n]).unwrap();
        let cfg = sample_cfg(InitialNoise::SigmaMax);
        let heun = sample_heun(
            &teacher.net,
            &Edm::default(),
            &ambiguous,
            &cfg,
            Some(&prefix),
            &mut rng::seeded(6),
        )
        .unwrap();
        let cp1 = sample_consistency(
            &student,
            &edm,
            &ambiguous,
            &cfg,
            1,
            Some(&prefix),
            &mut rng::seeded(7),
        )
        .unwrap();
        for (name, chunks) in [("heun", &heun), ("cp1", &cp1)] {
            let given = running.narrow(1, 0, given_rows).unwrap();
            let back = chunks.narrow(1, 0, given_rows).unwrap();
            assert!(
                common::max_abs_diff(&given, &back) < 1e-6,
                "{name}: the given rows come back as given"
            );
            // The predicted rows alone.
            let rest = chunks.narrow(1, given_rows, HORIZON - given_rows).unwrap();
            let (shares, near) = mode_shares(&points(&rest));
            eprintln!("{name}, prefix of mode {mode}: shares {shares:?}, near {near:.2}");
            assert!(
                shares[mode] > 0.95 && near > 0.9,
                "{name} continues mode {mode}: {shares:?} {near}"
            );
        }
    }
}
