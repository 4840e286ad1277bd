//! # ace-skills
//!
//! The two robot-facing skills ACE exposes to its planner: `MaskInterface` and `PickPlace`.
#![deny(missing_docs)]
