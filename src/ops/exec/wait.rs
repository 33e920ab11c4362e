//! Waiting for an `exec` program: its end or its timeout (then its whole tree is ended), and
//! the last `LOG_TAIL_BYTES` of its stdout and stderr kept for the node's log.

use super::LOG_TAIL_BYTES;
use crate::engine::op::OpError;

/// Reads a pipe to its end, keeping only the last `LOG_TAIL_BYTES`; returns the kept bytes and
/// how many were dropped before them.
fn read_tail(mut pipe: impl std::io::Read) -> (Vec<u8>, u64) {
    let mut kept = Vec::new();
    let mut dropped = 0u64;
    let mut chunk = vec![0u8; 64 << 10];
    loop {
        match pipe.read(&mut chunk) {
            Ok(0) | Err(_) => break,
            Ok(n) => {
                kept.extend_from_slice(&chunk[..n]);
                if kept.len() > 2 * LOG_TAIL_BYTES {
                    let cut = kept.len() - LOG_TAIL_BYTES;
                    kept.drain(..cut);
                    dropped += cut as u64;
                }
            }
        }
    }
    if kept.len() > LOG_TAIL_BYTES {
        let cut = kept.len() - LOG_TAIL_BYTES;
        kept.drain(..cut);
        dropped += cut as u64;
    }
    (kept, dropped)
}

/// Ends the program's whole tree: SIGTERM to its supervisor, which kills every descendant
/// and then exits.
fn end_tree(child: &std::process::Child) {
    if let Ok(pid) = i32::try_from(child.id()) {
        // SAFETY: kill(2) of one process; no memory is involved.
        unsafe {
            libc::kill(pid, libc::SIGTERM);
        }
    }
}

pub(super) fn wait_with_timeout(
    mut child: std::process::Child,
    timeout_s: Option<f64>,
) -> Result<std::process::Output, OpError> {
    let stdout = child.stdout.take().expect("piped");
    let stderr = child.stderr.take().expect("piped");
    let out_reader = std::thread::spawn(move || read_tail(stdout));
    let err_reader = std::thread::spawn(move || read_tail(stderr));
    let started = std::time::Instant::now();
    let status = loop {
        if let Some(status) = child.try_wait()? {
            break status;
        }
        if let Some(limit) = timeout_s
            && started.elapsed().as_secs_f64() > limit
        {
            end_tree(&child);
            let _ = child.wait();
            let _ = (out_reader.join(), err_reader.join());
            return Err(OpError::new(format!(
                "the program ran past its timeout of {limit} s (it and every process it \
                 started were killed)"
            )));
        }
        std::thread::sleep(std::time::Duration::from_millis(5));
    };
    // What the program left running (a background job holding the pipes open) ended with it:
    // the supervisor exits only once the program's whole tree is gone.
    let with_note = |(mut kept, dropped): (Vec<u8>, u64)| {
        if dropped > 0 {
            let mut note = format!("[… {dropped} earlier bytes not kept]\n").into_bytes();
            note.append(&mut kept);
            kept = note;
        }
        kept
    };
    Ok(std::process::Output {
        status,
        stdout: with_note(out_reader.join().unwrap_or_default()),
        stderr: with_note(err_reader.join().unwrap_or_default()),
    })
}
