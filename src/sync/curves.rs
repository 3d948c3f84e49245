//! Curve generation (Appendix 8.2.2–8.2.3); lands with the physics core.
