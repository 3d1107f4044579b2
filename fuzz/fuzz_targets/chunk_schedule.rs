//! The executor's chunk schedule under any sequence of chunks (well formed or not) and ticks at any times:
//! `accept` refuses what it cannot play without panicking, and whatever `tick` plays is a finite row of a
//! chunk it accepted, due no later than the tick (to a microsecond), played in order.
#![no_main]

use bus::msg::tidybot_msgs::ActionChunk;
use bus::msg::Header;
use bus::Time;
use executor::schedule::ChunkSchedule;
use libfuzzer_sys::arbitrary::{Result, Unstructured};

fn chunk(u: &mut Unstructured, now: Time) -> Result<ActionChunk> {
    // Mostly near what the policy sends (13 columns, 16 rows, 0.1 s), sometimes anything at all.
    let wild = u.ratio(1, 8)?;
    let action_dim = if wild { u.int_in_range(0..=32)? } else { 13 };
    let horizon = if wild {
        u.int_in_range(0..=64)?
    } else {
        u.int_in_range(1..=16)?
    };
    let n_obs_steps = if wild {
        u.arbitrary()?
    } else {
        u.int_in_range(1..=2)?
    };
    let dt = if wild { u.arbitrary()? } else { 0.1 };
    let values =
        horizon as usize * action_dim as usize + usize::from(wild && u.arbitrary::<bool>()?);
    let mut actions = Vec::with_capacity(values);
    for _ in 0..values {
        actions.push(if wild {
            u.arbitrary()?
        } else {
            u.int_in_range(-100..=100)? as f32 * 0.01
        });
    }
    let offset_ms: i32 = u.arbitrary()?;
    Ok(ActionChunk {
        header: Header::new(
            Time::from_nanos(now.as_nanos().saturating_add(offset_ms as i64 * 1_000_000)),
            "",
        ),
        n_obs_steps,
        dt,
        horizon,
        action_dim,
        actions,
        inference_latency_s: 0.0,
        model_id: String::new(),
    })
}

fn run(u: &mut Unstructured) -> Result<()> {
    let mut schedule =
        ChunkSchedule::new(u.int_in_range(0..=20)?).with_blending(u.int_in_range(0..=4)?);
    let mut now = Time::from_nanos(u.int_in_range(0..=i64::MAX / 2)?);
    let mut accepted: Vec<ActionChunk> = Vec::new();
    let mut last_played: Option<(Time, usize)> = None;
    while !u.is_empty() {
        match u.int_in_range(0..=3)? {
            0 => {
                let c = chunk(u, now)?;
                if schedule.accept(&c, now).is_ok() {
                    assert!(c.actions.iter().all(|v| v.is_finite()));
                    // After a clear an older stamp may come again: the newest chunk of a stamp is the one.
                    accepted.retain(|a| a.header.stamp != c.header.stamp);
                    accepted.push(c);
                }
            }
            1 => {
                if let Some(due) = schedule.tick(now) {
                    assert!(due.action.iter().all(|v| v.is_finite()), "{due:?}");
                    // The schedule plays a row up to half a microsecond early on purpose (a tick exactly on a
                    // due time despite rounding); never more.
                    assert!(
                        due.due.seconds_since(now) <= 1e-6,
                        "row due at {:?} played at {now:?}",
                        due.due
                    );
                    let source = accepted
                        .iter()
                        .rev()
                        .find(|c| c.header.stamp == due.chunk_stamp)
                        .expect("a row of a chunk that was accepted");
                    assert!(due.index < source.horizon as usize);
                    if let Some((stamp, index)) = last_played {
                        if stamp == due.chunk_stamp {
                            assert!(due.index > index, "row {} after row {index}", due.index);
                        }
                    }
                    last_played = Some((due.chunk_stamp, due.index));
                }
                let _ = schedule.next_period_after(now);
                assert!(schedule.executed_rows_left() <= 64);
            }
            2 => {
                schedule.clear();
                last_played = None;
            }
            _ => {
                // Time goes on by up to 1 s, or (rarely) jumps either way as a stepped clock would.
                let step: i64 = if u.ratio(1, 16)? {
                    u.arbitrary()?
                } else {
                    u.int_in_range(0..=1_000_000_000)?
                };
                now = Time::from_nanos(now.as_nanos().saturating_add(step));
            }
        }
    }
    Ok(())
}

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let _ = run(&mut Unstructured::new(data));
});
