//! The exec sandbox (Landlock, Linux 6.2+, ABI 3 required): a program may write only its node's
//! work folder (and the character devices `/dev/null`, `/dev/zero`, `/dev/full`, `/dev/tty`),
//! and read and execute the system's folders, its work folder (where its inputs are
//! materialised), its `tool` and the node's declared `read` paths. Everything else, the store
//! included, is out of reach; a path through a symbolic link is checked where it leads. The
//! rules are built in gra-repro before the program starts; the forked child only makes the
//! two system calls that enforce them (no allocation between fork and exec). A kernel without
//! Landlock fails the node (fail closed) unless the node opts out with `sandbox = "none"`.

use landlock::{
    ABI, Access, AccessFs, CompatLevel, Compatible, Ruleset, RulesetAttr, RulesetCreated,
    RulesetCreatedAttr, RulesetError, path_beneath_rules,
};
use std::path::{Path, PathBuf};

/// The Landlock ABI required (3: file truncation is controlled too).
pub const REQUIRED_ABI: ABI = ABI::V3;

/// Read-only (and executable) everywhere below these.
pub const SYSTEM_READ: &[&str] = &[
    "/usr", "/lib", "/lib32", "/lib64", "/bin", "/sbin", "/etc", "/opt", "/proc", "/sys", "/dev",
    "/run",
];

/// Devices a program may also write.
pub const WRITABLE_DEVICES: &[&str] = &["/dev/null", "/dev/zero", "/dev/full", "/dev/tty"];

/// The ruleset of a program with work folder `work` and extra read paths `read` (absolute).
pub fn ruleset(work: &Path, read: &[PathBuf]) -> Result<RulesetCreated, RulesetError> {
    let read_access = AccessFs::from_read(REQUIRED_ABI);
    Ruleset::default()
        .set_compatibility(CompatLevel::HardRequirement)
        .handle_access(AccessFs::from_all(REQUIRED_ABI))?
        .create()?
        .add_rules(path_beneath_rules(SYSTEM_READ, read_access))?
        .add_rules(path_beneath_rules(read, read_access))?
        .add_rules(path_beneath_rules(
            WRITABLE_DEVICES,
            AccessFs::ReadFile | AccessFs::WriteFile,
        ))?
        .add_rules(path_beneath_rules([work], AccessFs::from_all(REQUIRED_ABI)))
}

/// Enforces `ruleset` on the calling process: for `Command::pre_exec`, between fork and exec,
/// where it makes only the `prctl(NO_NEW_PRIVS)` and `landlock_restrict_self` system calls.
pub fn enforce(ruleset: RulesetCreated) -> std::io::Result<()> {
    match ruleset.restrict_self() {
        Ok(_) => Ok(()),
        Err(_) => Err(std::io::Error::from_raw_os_error(libc::EPERM)),
    }
}
