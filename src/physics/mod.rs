//! Physics of the dog clutch engagement with a countershaft brake (thesis Chapter 2).
pub mod analytical;
pub mod chamber;
pub mod numerical;
pub mod pneumatics;
pub mod reverse;
