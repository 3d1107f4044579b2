use super::*;

const DT: f64 = 0.1;

fn chunk(stamp_s: f64, horizon: usize) -> ActionChunk {
    let mut c = ActionChunk {
        n_obs_steps: 2,
        dt: DT,
        horizon: horizon as u32,
        action_dim: ACTION_DIM as u32,
        // Row k holds k in every column, so a played action names its row.
        actions: (0..horizon).flat_map(|k| [k as f32; ACTION_DIM]).collect(),
        ..Default::default()
    };
    c.header.stamp = Time::from_secs_f64(stamp_s);
    c
}

fn at(s: f64) -> Time {
    Time::from_secs_f64(s)
}

#[test]
fn rows_play_in_order_on_their_due_times() {
    let mut s = ChunkSchedule::new(8);
    s.accept(&chunk(10.0, 16), at(10.0)).unwrap();
    // Row 1 (n_obs - 1) is due at the stamp, row k at stamp + (k - 1) dt.
    for (i, k) in (1..9).enumerate() {
        let a = s.tick(at(10.0 + i as f64 * DT)).unwrap();
        assert_eq!((a.index, a.action[0] as usize), (k, k));
        assert_eq!(a.due, at(10.0 + (k as f64 - 1.0) * DT));
    }
    assert_eq!(s.counters().actions_played, 8);
    assert_eq!(s.counters().actions_skipped, 0);
    assert_eq!(s.executed_rows_left(), 0);
}

#[test]
fn latency_skips_the_rows_already_past_due() {
    let mut s = ChunkSchedule::new(8);
    // The chunk arrives 0.25 s after its observation: rows 1 and 2 are past, row 3 is due now.
    s.accept(&chunk(10.0, 16), at(10.25)).unwrap();
    let a = s.tick(at(10.25)).unwrap();
    assert_eq!(a.index, 3);
    assert_eq!(s.counters().actions_skipped, 2);
}

#[test]
fn a_second_tick_within_one_period_plays_nothing_new() {
    let mut s = ChunkSchedule::new(8);
    s.accept(&chunk(10.0, 16), at(10.0)).unwrap();
    assert_eq!(s.tick(at(10.0)).unwrap().index, 1);
    assert!(s.tick(at(10.05)).is_none());
    assert_eq!(s.tick(at(10.1)).unwrap().index, 2);
    assert_eq!(s.counters().underruns, 0);
}

#[test]
fn a_late_chunk_uses_the_reserve_then_underruns() {
    let mut s = ChunkSchedule::new(2);
    s.accept(&chunk(0.0, 4), at(0.0)).unwrap();
    let played: Vec<usize> = (0..5)
        .filter_map(|i| s.tick(at(i as f64 * DT)).map(|a| a.index))
        .collect();
    assert_eq!(played, vec![1, 2, 3]);
    let c = s.counters();
    assert_eq!(c.reserve_ticks, 1, "row 3 is past n_action_steps = 2");
    assert_eq!(c.underruns, 2, "ticks 3 and 4 had nothing due");
}

#[test]
fn the_period_grid_follows_the_chunk_in_charge() {
    let mut s = ChunkSchedule::new(8);
    assert_eq!(s.next_period_after(at(1.0)), None);
    s.accept(&chunk(10.0, 4), at(10.03)).unwrap();
    assert_eq!(s.next_period_after(at(9.95)), Some(at(10.0)));
    assert_eq!(s.next_period_after(at(10.03)), Some(at(10.1)));
    // Exactly on a due time: the next one (the row due now is played at this instant).
    assert_eq!(s.next_period_after(at(10.1)), Some(at(10.2)));
    // Past the horizon the grid goes on, so underruns are counted once per period.
    assert_eq!(s.next_period_after(at(11.05)), Some(at(11.1)));
    let first = s.tick(at(10.03)).unwrap();
    assert!(first.first_of_chunk && first.chunk_stamp == at(10.0));
    assert!(!s.tick(at(10.1)).unwrap().first_of_chunk);
}

#[test]
fn blending_eases_from_the_replaced_chunk_into_the_new_one() {
    let mut s = ChunkSchedule::new(8).with_blending(3);
    s.accept(&chunk(10.0, 16), at(10.0)).unwrap();
    s.tick(at(10.0)).unwrap();
    // A new chunk whose rows are all 100: at 10.3 the old one has row 4 (value 4), the new row 1.
    let mut new = chunk(10.3, 16);
    new.actions.iter_mut().for_each(|v| *v = 100.0);
    s.accept(&new, at(10.3)).unwrap();
    let gripper = bus::layout::ACTION_DIM - 1;
    let played: Vec<f32> = (0..5)
        .map(|i| s.tick(at(10.3 + i as f64 * DT)).unwrap().action[gripper])
        .collect();
    // Weights 1/4, 2/4, 3/4 of the new chunk against the old rows 4, 5, 6; then the new chunk alone.
    let expected = [
        0.25 * 100.0 + 0.75 * 4.0,
        0.5 * 100.0 + 0.5 * 5.0,
        0.75 * 100.0 + 0.25 * 6.0,
        100.0,
        100.0,
    ];
    for (p, e) in played.iter().zip(expected) {
        assert!((p - e).abs() < 1e-4, "{played:?} against {expected:?}");
    }
    // Without blending the new chunk plays at once.
    let mut plain = ChunkSchedule::new(8);
    plain.accept(&chunk(10.0, 16), at(10.0)).unwrap();
    plain.accept(&new, at(10.3)).unwrap();
    assert_eq!(plain.tick(at(10.3)).unwrap().action[gripper], 100.0);
}

#[test]
fn no_chunk_is_an_underrun() {
    let mut s = ChunkSchedule::new(8);
    assert!(s.tick(at(1.0)).is_none());
    assert_eq!(s.counters().underruns, 1);
}

#[test]
fn a_newer_chunk_takes_over_and_counts_an_overlap() {
    let mut s = ChunkSchedule::new(8);
    s.accept(&chunk(10.0, 16), at(10.0)).unwrap();
    s.tick(at(10.0)).unwrap();
    s.accept(&chunk(10.3, 16), at(10.3)).unwrap();
    assert_eq!(s.counters().overlaps, 1);
    assert_eq!(s.tick(at(10.3)).unwrap().index, 1);
    assert_eq!(s.current_stamp(), Some(at(10.3)));
}

#[test]
fn old_stale_and_malformed_chunks_are_refused() {
    let mut s = ChunkSchedule::new(8);
    s.accept(&chunk(10.0, 16), at(10.0)).unwrap();
    assert_eq!(
        s.accept(&chunk(9.0, 16), at(10.0)),
        Err(Refusal::OutOfOrder)
    );
    assert_eq!(
        s.accept(&chunk(10.0, 16), at(10.0)),
        Err(Refusal::OutOfOrder)
    );
    assert_eq!(s.accept(&chunk(11.0, 4), at(20.0)), Err(Refusal::Stale));
    let mut nan = chunk(12.0, 16);
    nan.actions[5] = f32::NAN;
    assert!(matches!(
        s.accept(&nan, at(12.0)),
        Err(Refusal::Malformed(_))
    ));
    let mut short = chunk(12.0, 16);
    short.actions.pop();
    assert!(matches!(
        s.accept(&short, at(12.0)),
        Err(Refusal::Malformed(_))
    ));
    for dt in [0.0, 1e-300, 1e300, f64::NAN, -0.1] {
        let mut bad_dt = chunk(12.0, 16);
        bad_dt.dt = dt;
        assert!(
            matches!(s.accept(&bad_dt, at(12.0)), Err(Refusal::Malformed(_))),
            "dt {dt}"
        );
    }
    // One chunk from the future would make every real chunk after it out of order: refused.
    assert_eq!(
        s.accept(&chunk(1000.0, 16), at(12.0)),
        Err(Refusal::FromTheFuture)
    );
    assert_eq!(s.counters().chunks_refused, 11);
    // The first chunk is still in charge, and the next real one takes over.
    assert_eq!(s.current_stamp(), Some(at(10.0)));
    assert_eq!(s.accept(&chunk(12.05, 16), at(12.0)), Ok(()));
}

proptest::proptest! {
    /// Whatever the tick times, rows come out strictly increasing, each at or after its due time, and
    /// every executable row is played or skipped exactly once.
    #[test]
    fn rows_are_monotone_and_accounted_for(gaps in proptest::collection::vec(0.0f64..0.35, 1..40)) {
        let mut s = ChunkSchedule::new(8);
        s.accept(&chunk(5.0, 16), at(5.0)).unwrap();
        let (mut t, mut last) = (5.0, None);
        for g in gaps {
            t += g;
            if let Some(a) = s.tick(at(t)) {
                proptest::prop_assert!(last.is_none_or(|l| a.index > l));
                proptest::prop_assert!(a.due <= at(t + 1e-6));
                last = Some(a.index);
            }
        }
        let c = s.counters();
        proptest::prop_assert!(c.actions_played + c.actions_skipped <= 15);
        // Past the horizon every executable row (1..16) was played or skipped, exactly once.
        s.tick(at(t.max(5.0) + 2.0));
        let c = s.counters();
        proptest::prop_assert_eq!(c.actions_played + c.actions_skipped, 15);
    }
}
