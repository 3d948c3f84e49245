//! Helpers shared by the integration tests (`mod common;` in each).
#![allow(dead_code)]

mod kit;
pub use kit::*;
