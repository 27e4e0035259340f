//! What the commands `vrd info`, `vrd check`, `vrd identify` and `vrd simulate` compute behind their
//! options, for the command line and the Python package alike (`crates/vr-py`): the checks of the
//! options with their messages, the figures, and the JSON objects of `--json` with their `inputs`.
//! Printing, progress bars and the files a command writes stay with the command line.
//!
//! Errors are a [`CommandError`]: its message is the one `vrd` prints after `error: `.

use std::fmt;
use std::path::Path;

use vr_control::ControlError;
use vr_core::{CoreError, Magnetics, Motor};

pub mod identify;
pub mod info;
pub mod simulate;

/// The error of a command: its [`Display`](fmt::Display) is the message `vrd` prints after `error: `.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum CommandError {
    /// An option refused, alone or with another one: `option` names it as `vrd` spells it
    /// (`--model`; the Python package's keyword of the same name), the message says its value or
    /// what it conflicts with, and what is allowed.
    Option {
        /// The option, e.g. `--model`.
        option: &'static str,
        /// The whole message, which names the option.
        message: String,
    },
    /// What vr-core refuses: a file (named, with the line and column where there are any), a
    /// measurement, a parameter (named).
    Core(CoreError),
    /// What vr-control refuses: a drive's configuration, a run.
    Control(ControlError),
}

impl CommandError {
    /// An [`CommandError::Option`] error.
    pub fn option(option: &'static str, message: impl Into<String>) -> Self {
        CommandError::Option { option, message: message.into() }
    }
}

impl fmt::Display for CommandError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            CommandError::Option { message, .. } => f.write_str(message),
            CommandError::Core(e) => e.fmt(f),
            CommandError::Control(e) => e.fmt(f),
        }
    }
}

// No `source`: the message is whole (a reporter that prints the chain would say it twice).
impl std::error::Error for CommandError {}

impl From<CoreError> for CommandError {
    fn from(e: CoreError) -> Self {
        CommandError::Core(e)
    }
}

impl From<ControlError> for CommandError {
    fn from(e: ControlError) -> Self {
        CommandError::Control(e)
    }
}

/// Result alias of the commands.
pub type Result<T> = core::result::Result<T, CommandError>;

/// Load and validate a motor file as every `vrd` command does ([`crate::tables::load_motor`]), the
/// error naming the file: `FILE:LINE:COLUMN: ...` for a syntax error, `FILE: ...` for anything else
/// (a table's error names its own file and line already). The motor's warnings are
/// [`Motor::warnings`] (`vrd` prints them).
pub fn load_motor(path: &Path) -> Result<Motor<Magnetics>> {
    crate::tables::load_motor(path).map_err(|e| {
        CommandError::Core(match e {
            CoreError::Table { .. } => e,
            e => {
                let m = e.to_string();
                // A syntax error carries its line and column ("3:5: ..."); anything else is a sentence.
                CoreError::InFile(if m.starts_with(|c: char| c.is_ascii_digit()) {
                    format!("{}:{m}", path.display())
                } else {
                    format!("{}: {m}", path.display())
                })
            }
        })
    })
}

/// The speed a profile is designed at (`vrd profile` and `vrd export`, the Python `profile`): the
/// one given, or zero for a strategy whose design does not depend on it; `speed-scheduled` and
/// `min-bus-voltage` refuse to go without (an [`CommandError::Option`] on `--speed`; `what` names
/// the command in the message).
pub fn design_speed(strategy: &str, speed: Option<f64>, what: &str) -> Result<f64> {
    match speed {
        Some(w) => Ok(w),
        None if matches!(strategy, "speed-scheduled" | "min-bus-voltage") => Err(CommandError::option(
            "--speed",
            format!(
                "{what} --strategy {strategy} needs --speed W: its design depends on the speed (rad/s, m/s, or \
                 with a unit, e.g. 750rpm)"
            ),
        )),
        None => Ok(0.0),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn root() -> &'static Path {
        Path::new(env!("CARGO_MANIFEST_DIR"))
    }

    #[test]
    fn a_motor_file_error_names_the_file_and_the_place() {
        let e = load_motor(Path::new("no/such/motor.ron")).unwrap_err();
        assert!(e.to_string().starts_with("no/such/motor.ron: cannot read"), "{e}");
        let dir = std::env::temp_dir().join(format!("vr-drive-commands-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let bad = dir.join("bad.ron");
        std::fs::write(&bad, "Motor(\n  name: \"x\",\n  geometry: Rotating(teeth: 0, phases: 3),\n").unwrap();
        let e = load_motor(&bad).unwrap_err().to_string();
        // `FILE:LINE:COLUMN: ...`, the file name glued to the place.
        let rest = e.strip_prefix(&format!("{}:", bad.display())).unwrap_or_else(|| panic!("{e}"));
        assert!(rest.starts_with(|c: char| c.is_ascii_digit()), "{e}");
        std::fs::remove_dir_all(&dir).ok();
        assert_eq!(load_motor(&root().join("examples/motors/srm-8-6.ron")).unwrap().n_phases(), 4);
    }

    #[test]
    fn a_speed_dependent_design_without_a_speed_names_the_option() {
        assert_eq!(design_speed("min-copper", None, "profile"), Ok(0.0));
        assert_eq!(design_speed("speed-scheduled", Some(30.0), "profile"), Ok(30.0));
        for s in ["speed-scheduled", "min-bus-voltage"] {
            let e = design_speed(s, None, "export").unwrap_err();
            assert!(matches!(e, CommandError::Option { option: "--speed", .. }), "{e:?}");
            assert!(e.to_string().starts_with(&format!("export --strategy {s} needs --speed W")), "{e}");
        }
    }
}
