//! Report: JSON and SVG of a diagnosis.
