//! Contact sheets of retargeted clips.
