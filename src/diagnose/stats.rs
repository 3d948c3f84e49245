//! Statistics mode: engagement statistics against the candidate effects.
