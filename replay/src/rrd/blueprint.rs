//! The layout an episode's recording opens with: the robot and scene in 3-D on the left; on the right both
//! cameras, the state, action, joint and latency plots in tabs, and the episode's events.

use rerun::blueprint::{
    Blueprint, Horizontal, Spatial2DView, Spatial3DView, Tabs, TextLogView, TimePanel,
    TimeSeriesView, Vertical,
};

pub fn episode_layout() -> Blueprint {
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
