//! The end of an episode: once everything stamped up to its END has arrived, the recording is finished and
//! named, a successful demonstration goes into the dataset whole, and the episode is announced.

use super::*;

impl Recorder {
    /// Finishes the episode whose END has come, once everything stamped up to the END has arrived.
    pub(super) fn end_if_complete(&mut self) -> Result<Option<Recorded>> {
        let Some(take) = &self.take else {
            return Ok(None);
        };
        let Some((end, arrived)) = &take.ending else {
            return Ok(None);
        };
        let complete = match self.lockstep {
            Some(_) => self.newest_tick.is_some_and(|t| t >= end.header.stamp),
            None => arrived.elapsed() >= END_GRACE,
        };
        if !complete {
            return Ok(None);
        }
        let take = self.take.take().expect("checked above");
        Ok(Some(self.finish_ended(take)?))
    }

    /// Finishes an episode with the verdict of its END, or as cut short if it has none.
    pub(super) fn finish_ended(&mut self, take: Take) -> Result<Recorded> {
        let Some((end, _)) = &take.ending else {
            return self.finish(take, false, "cut short: a new episode started");
        };
        let success = end.success;
        let verdict = match (success, end.detail.is_empty()) {
            (true, true) => "success".to_string(),
            (false, true) => "failure".to_string(),
            (_, false) => end.detail.clone(),
        };
        self.finish(take, success, &verdict)
    }

    /// Lock-stepped, the daemons publish a tick's state after answering it: the last frame's may still be
    /// on its way.
    fn wait_for_states(&mut self, t: Time) {
        if self.lockstep.is_none() {
            return;
        }
        let deadline = Instant::now() + LAST_STATE_WAIT;
        while Instant::now() < deadline {
            self.base.take_in();
            self.arm.take_in();
            let has = |s: Option<Time>| s.is_some_and(|s| s >= t);
            if has(self.base.newest_stamp()) && has(self.arm.newest_stamp()) {
                return;
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    /// Completes the recording; a successful demonstration also goes into the dataset. The episode's
    /// memory goes back to the kernel afterwards (`memory`).
    pub(super) fn finish(&mut self, take: Take, success: bool, verdict: &str) -> Result<Recorded> {
        let recorded = self.write_out(take, success, verdict);
        super::memory::release_freed_memory();
        recorded
    }

    fn write_out(&mut self, mut take: Take, success: bool, verdict: &str) -> Result<Recorded> {
        if let Some((t, images)) = take.pending.take() {
            self.wait_for_states(t);
            self.write_frame(&mut take, t, images)?;
        }
        let end_s = match &take.ending {
            Some((end, _)) => take.robot_time_s(end.header.stamp),
            None => take.last_frame_s,
        };
        take.recorder
            .event(take.step, end_s, &format!("end: {verdict}"))?;
        let demonstration = !take.policy_in_charge && success && !take.frames.is_empty();
        let (seed, index) = (take.start.seed, take.start.episode_index);
        let (dataset_episode, rrd) = match (self.config.dataset.clone(), demonstration) {
            (Some(root), true) => {
                let writer = self.dataset_writer(&root, &take.frames[0])?;
                let kept = writer.append(&Episode {
                    task: take.start.task.clone(),
                    frames: std::mem::take(&mut take.frames),
                })?;
                let rrd = root.join("rrd").join(format!("episode_{kept:06}.rrd"));
                (Some(kept), rrd)
            }
            _ => (None, free_path(&self.config.rrd_dir, seed)),
        };
        if let Some(dir) = rrd.parent() {
            std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        }
        let frames = take.step as usize;
        let rrd = take.recorder.finish(&rrd)?;
        let recorded = Recorded {
            episode_index: index,
            seed,
            rrd,
            dataset_episode,
            frames,
            verdict: verdict.to_string(),
        };
        self.announce(&recorded);
        tracing::info!("episode {index} (seed {seed}): {verdict}, {frames} frames");
        Ok(recorded)
    }

    fn dataset_writer(&mut self, root: &Path, first: &Frame) -> Result<&mut DatasetWriter> {
        if self.dataset.is_none() {
            let size = (first.images[0].width, first.images[0].height);
            self.dataset = Some(DatasetWriter::create_or_append(root, FPS, size)?);
        }
        Ok(self.dataset.as_mut().expect("opened above"))
    }

    fn announce(&self, recorded: &Recorded) {
        let values = [
            ("episode_index", recorded.episode_index.to_string()),
            ("seed", recorded.seed.to_string()),
            ("rrd", recorded.rrd.display().to_string()),
            (
                "dataset_episode",
                recorded
                    .dataset_episode
                    .map_or(String::new(), |i| i.to_string()),
            ),
            ("frames", recorded.frames.to_string()),
            ("frames_dropped", self.frames_dropped.to_string()),
        ]
        .map(|(key, value)| KeyValue {
            key: key.into(),
            value,
        })
        .to_vec();
        let mut status = Status {
            level: Status::OK,
            node: NODE_NAME.into(),
            code: "recorded".into(),
            message: recorded.verdict.clone(),
            values,
            ..Default::default()
        };
        if let Err(e) = self.status.publish(&mut status) {
            tracing::warn!("status not published: {e}");
        }
    }
}

/// Where the recording of an episode on scene `seed` goes (evaluations name their episodes by scene).
pub fn rrd_path(dir: &Path, seed: u64) -> PathBuf {
    dir.join(format!("episode_seed_{seed:06}.rrd"))
}

/// [`rrd_path`], or the first free `episode_seed_<seed>.N.rrd` beside it: a recording already there is
/// never overwritten.
fn free_path(dir: &Path, seed: u64) -> PathBuf {
    let first = rrd_path(dir, seed);
    if !first.exists() {
        return first;
    }
    (1..)
        .map(|n| dir.join(format!("episode_seed_{seed:06}.{n}.rrd")))
        .find(|p| !p.exists())
        .expect("some name is free")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_existing_recording_is_never_overwritten() {
        let dir = tempfile::tempdir().unwrap();
        let first = free_path(dir.path(), 7);
        assert!(first.ends_with("episode_seed_000007.rrd"));
        std::fs::write(&first, b"x").unwrap();
        let second = free_path(dir.path(), 7);
        assert!(second.ends_with("episode_seed_000007.1.rrd"));
    }
}
