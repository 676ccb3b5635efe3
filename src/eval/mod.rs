//! Evaluation against the simulator's truth: the paper's pose metrics (`pose`), people found
//! late or never (`missed`).
//! Tracking and segmentation metrics live in `perception::metrics`.

pub mod missed;
pub mod pose;
