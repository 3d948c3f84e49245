//! Gearbox plant (placeholder).
