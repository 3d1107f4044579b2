//! The layout an episode's recording opens with: the robot and scene in 3-D on the left; on the right both
//! cameras, the state, action, joint and latency plots in tabs, and the episode's events.

use std::sync::OnceLock;

use anyhow::Result;
use rerun::blueprint::{
    Blueprint, BlueprintActivation, Horizontal, Spatial2DView, Spatial3DView, Tabs, TextLogView,
    TimePanel, TimeSeriesView, Vertical,
};
use rerun::log::LogMsg;

/// Puts the episode layout into `stream`, active and the default (what `with_blueprint` does).
///
/// Its messages are made once per process and copied into each recording: rerun 0.36 makes a blueprint's
/// messages through an in-memory recording whose sink holds that recording (a cycle), so it is never
/// dropped, nor its batcher thread. Made per recording, that leaked a thread and about 150 KB each (a
/// recorder had 781 threads and 85 MB more after 15 minutes of soak).
pub fn send_episode_layout(stream: &rerun::RecordingStream) -> Result<()> {
    for msg in layout_messages()? {
        stream.record_msg(msg.clone());
    }
    Ok(())
}

fn layout_messages() -> Result<&'static [LogMsg]> {
    static MESSAGES: OnceLock<Vec<LogMsg>> = OnceLock::new();
    if let Some(messages) = MESSAGES.get() {
        return Ok(messages);
    }
    let (scratch, storage) = rerun::RecordingStreamBuilder::new(APPLICATION_ID).memory()?;
    episode_layout().send(&scratch, BlueprintActivation::default())?;
    // The scratch recording's own store info is not the blueprint's.
    let messages: Vec<LogMsg> = storage
        .take()
        .into_iter()
        .filter(|msg| msg.store_id().kind() == rerun::StoreKind::Blueprint)
        .collect();
    anyhow::ensure!(!messages.is_empty(), "rerun made no blueprint messages");
    Ok(MESSAGES.get_or_init(|| messages))
}

/// The application every recording of an episode belongs to (the blueprint is the application's).
pub const APPLICATION_ID: &str = "tidybot";

fn episode_layout() -> Blueprint {
    let cameras = Horizontal::new([
        Spatial2DView::new("base camera")
            .with_origin("camera/base")
            .into(),
        Spatial2DView::new("wrist camera")
            .with_origin("camera/wrist")
            .into(),
    ]);
    let plots = Tabs::new([
        TimeSeriesView::new("state").with_origin("state").into(),
        TimeSeriesView::new("action").with_origin("action").into(),
        TimeSeriesView::new("arm joints")
            .with_origin("robot/joints")
            .into(),
        TimeSeriesView::new("policy latency")
            .with_origin("policy")
            .into(),
    ]);
    let right = Vertical::new([
        cameras.into(),
        plots.into(),
        TextLogView::new("events").with_origin("events").into(),
    ])
    .with_row_shares([2.0, 2.0, 1.0]);
    let root = Horizontal::new([
        Spatial3DView::new("robot and scene")
            .with_origin("world")
            .into(),
        right.into(),
    ])
    .with_column_shares([3.0, 2.0]);
    Blueprint::new(root).with_time_panel(TimePanel::new().with_timeline("step"))
}
