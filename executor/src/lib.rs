//! The chunk executor: turns the policy's action chunks into per-tick base and arm targets on the robot's
//! clock (`docs/spec/stack.md` section 4).

pub mod node;
pub mod schedule;
pub mod timing;

pub use schedule::{ChunkSchedule, Counters, DueAction, Refusal};
