//! Physics of the dog clutch engagement with a countershaft brake (thesis Chapter 2).
pub mod pneumatics;
