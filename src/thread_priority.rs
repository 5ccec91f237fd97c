//! Thread priorities: what a cell's threads ask of the OS so that the ones a cell cannot wait
//! for (the control loop, the camera) run first. Linux only, as the rest of the daemon.

/// Asks the OS to run the calling thread with real-time (FIFO) priority `priority` (1–99, the
/// higher first), as controller and camera threads of real cells run; without it a loaded
/// machine wakes them up to milliseconds late. Needs root or CAP_SYS_NICE; returns false
/// (and the thread keeps its normal priority) where that is not granted.
pub fn request_realtime(priority: i32) -> bool {
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: plain syscall on the current thread with a valid parameter struct.
    unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &param) == 0 }
}
