//! SIGTERM / SIGINT as a flag that long-running commands poll, so that they return normally
//! and drop what they hold (iceoryx2 nodes remove their files under /tmp/iceoryx2 on drop;
//! killed by the default action they would leave them behind).

use std::sync::Arc;
use std::sync::atomic::AtomicBool;

/// A flag that turns true on the first SIGTERM or SIGINT. A second one while the first is
/// being handled ends the process at once (status 1): the operator insists.
pub fn stop_flag() -> std::io::Result<Arc<AtomicBool>> {
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT] {
        signal_hook::flag::register_conditional_shutdown(sig, 1, stop.clone())?;
        signal_hook::flag::register(sig, stop.clone())?;
    }
    Ok(stop)
}
