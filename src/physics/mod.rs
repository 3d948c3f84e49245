//! Physics of the dog clutch engagement with a countershaft brake (thesis Chapter 2).
pub mod analytical;
pub mod chamber;
pub mod map;
pub mod numerical;
pub mod pneumatics;
pub mod reference;
pub mod reverse;
pub mod stats;
