//! Study planning: a study file is read in two stages, deserialized into
//! [`spec::StudySpec`] (mirroring the JSON), then resolved into a validated
//! [`plan::Plan`] of concrete cases. Nothing past the plan re-checks input.

pub mod claims;
pub mod locate;
pub mod plan;
pub mod sample;
pub mod shard;
pub mod spec;

pub use plan::{Axis, AxisKind, Case, Cases, ColumnDef, Plan, StudyError};
pub use shard::Shard;
