//! Evaluation against the simulator's truth: the paper's pose metrics (`pose`).
//! Tracking and segmentation metrics live in `perception::metrics`.

pub mod pose;
