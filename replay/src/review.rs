//! Reviewing and re-running a recorded episode: `replay show` writes it as a rerun recording (both cameras,
//! state, action and the paths, on the step and robot-time timelines), `replay run` plays its recorded
//! actions in the simulator on the scene it was recorded on and reports whether the task succeeded again.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use bus::layout::ACTION_DIM;
use serde::Serialize;
use sim::episode::{run_episode, EpisodeOptions};
use sim::stack::TeleopCommand;
use sim::Task;

use crate::rrd::EpisodeRecorder;
use dataset::Dataset;

/// The task an episode's instruction names.
pub fn task_of(instruction: &str) -> Result<Task> {
    Task::ALL
        .into_iter()
        .find(|t| t.instruction() == instruction)
        .with_context(|| format!("no simulated task has the instruction `{instruction}`"))
}

/// Writes episode `index` of `dataset` to `out` as a rerun recording.
pub fn show(dataset: &Path, index: usize, out: &Path) -> Result<PathBuf> {
    let d = Dataset::open(dataset)?;
    let frames = d.load_episode(index)?;
    let row = &d.episodes()[index];
    let dir = out.parent().unwrap_or(Path::new("."));
    let mut recorder = EpisodeRecorder::create(dir, &format!("dataset-episode-{index}"))?;
    recorder.event(0, 0.0, &format!("episode {index}: {}", row.task))?;
    for (k, f) in frames.iter().enumerate() {
        let images = [f.images[0].decode()?, f.images[1].decode()?];
        recorder.step(
            k as i64,
            f.timestamp as f64,
            [&images[0], &images[1]],
            &f.state,
            &f.action,
        )?;
    }
    recorder.finish(out)
}

/// A recorded episode's task, its actions (each checked: 13 finite values) and the state at each.
pub struct RecordedEpisode {
    pub task: Task,
    pub actions: Vec<[f32; ACTION_DIM]>,
    pub states: Vec<Vec<f32>>,
}

/// Episode `index` of `dataset` as a [`RecordedEpisode`].
pub fn recorded_episode(dataset: &Path, index: usize) -> Result<RecordedEpisode> {
    let d = Dataset::open(dataset)?;
    let frames = d.load_episode(index)?;
    let task = task_of(&d.episodes()[index].task)?;
    let mut actions = Vec::with_capacity(frames.len());
    let states = frames.iter().map(|f| f.state.clone()).collect();
    for (k, f) in frames.iter().enumerate() {
        let a: [f32; ACTION_DIM] = f.action.as_slice().try_into().map_err(|_| {
            anyhow::anyhow!(
                "frame {k}: action has {} values, not {ACTION_DIM}",
                f.action.len()
            )
        })?;
        if !a.iter().all(|v| v.is_finite()) {
            bail!("frame {k}: the recorded action is not finite");
        }
        actions.push(a);
    }
    Ok(RecordedEpisode {
        task,
        actions,
        states,
    })
}

#[derive(Debug, Clone, Serialize)]
pub struct RunOutcome {
    pub episode: usize,
    pub task: Task,
    pub seed: u64,
    pub actions: usize,
    /// On a real robot nobody judges: false, with `judged` false.
    pub success: bool,
    pub judged: bool,
    pub elapsed_s: f64,
    /// Over the bus: the largest distance (m) of the base and of the tool (in base_link) from the recorded
    /// states while the actions played.
    pub base_error_m: Option<f64>,
    pub tool_error_m: Option<f64>,
}

/// Plays the recorded actions of episode `index` in the simulator on scene `seed` (the one it was recorded
/// on), one per policy step, and judges the result. After the last action the targets hold.
pub fn run(dataset: &Path, index: usize, seed: u64) -> Result<RunOutcome> {
    let recorded = recorded_episode(dataset, index)?;
    let task = recorded.task;
    let actions: Vec<TeleopCommand> = recorded
        .actions
        .iter()
        .map(TeleopCommand::from_action)
        .collect();
    let mut next = 0;
    let outcome = run_episode(
        task,
        seed,
        EpisodeOptions::states_only(),
        |_, _| {
            let command = actions.get(next).copied();
            next += 1;
            command
        },
        |_| {},
    );
    Ok(RunOutcome {
        episode: index,
        task,
        seed,
        actions: actions.len(),
        success: outcome.metrics.success,
        judged: true,
        elapsed_s: outcome.metrics.elapsed_s,
        base_error_m: None,
        tool_error_m: None,
    })
}
