//! Who holds what: this process's identity (host, pid, start time) and whether another process is
//! still alive. Used to name temporary files and leases so gc can tell abandoned ones from live ones.
//!
//! A pid alone can be reused after its process dies; where `/proc` exists the process start time is
//! recorded too and must match. Processes on other hosts cannot be checked: their leases and
//! temporary files count as live (gc is conservative) until they are a day old.

use std::sync::OnceLock;

/// This process's identity.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ProcessId {
    pub host: String,
    pub pid: u32,
    /// Start time in clock ticks since boot (`/proc/<pid>/stat` field 22), 0 when unknown.
    pub start: u64,
}

pub fn current() -> &'static ProcessId {
    static ME: OnceLock<ProcessId> = OnceLock::new();
    ME.get_or_init(|| {
        let pid = std::process::id();
        ProcessId {
            host: hostname(),
            pid,
            start: start_time(pid).unwrap_or(0),
        }
    })
}

fn hostname() -> String {
    let mut buf = [0u8; 256];
    // SAFETY: the buffer is valid for `buf.len()` bytes; gethostname writes at most that many.
    let rc = unsafe { libc::gethostname(buf.as_mut_ptr() as *mut libc::c_char, buf.len()) };
    let raw = if rc == 0 {
        let end = buf.iter().position(|&b| b == 0).unwrap_or(buf.len());
        String::from_utf8_lossy(&buf[..end]).into_owned()
    } else {
        String::new()
    };
    let clean: String = raw
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '.' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect();
    if clean.is_empty() {
        "unknown".into()
    } else {
        clean
    }
}

/// Start time of `pid` from /proc, if readable.
pub fn start_time(pid: u32) -> Option<u64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // The command name (field 2) may contain spaces and parentheses: parse after the last ')'.
    let rest = &stat[stat.rfind(')')? + 1..];
    // rest starts at field 3 (state); the start time is field 22, i.e. index 19 here.
    rest.split_whitespace().nth(19)?.parse().ok()
}

/// Whether the process (`host`, `pid`, `start`) still runs. Other hosts: assumed alive.
pub fn is_alive(host: &str, pid: u32, start: u64) -> bool {
    if host != current().host {
        return true;
    }
    if pid == 0 || pid > i32::MAX as u32 {
        return false;
    }
    // SAFETY: signal 0 performs only the existence and permission check.
    let rc = unsafe { libc::kill(pid as libc::pid_t, 0) };
    let exists = rc == 0 || std::io::Error::last_os_error().raw_os_error() == Some(libc::EPERM);
    if !exists {
        return false;
    }
    match (start, start_time(pid)) {
        (0, _) | (_, None) => true,
        (want, Some(got)) => want == got,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn self_is_alive_and_a_finished_child_is_not() {
        let me = current();
        assert!(is_alive(&me.host, me.pid, me.start));
        assert!(
            !is_alive(&me.host, me.pid, me.start + 1),
            "pid reused with another start time"
        );
        let mut child = std::process::Command::new("true").spawn().unwrap();
        let pid = child.id();
        child.wait().unwrap();
        assert!(!is_alive(&me.host, pid, 0));
        assert!(is_alive("some-other-host", pid, 0));
    }
}
