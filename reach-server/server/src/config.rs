//! Settings from three places: a TOML file (`--config`), `RLGP_*` environment variables and
//! flags, in rising order of precedence, all checked by the same parsers.
//!
//! The file's keys are the long flags' names with `_` (or `-`): `listen = "0.0.0.0:50051"`,
//! `max_library_paths = 20000`, `reflection = true`. A key becomes the words of its flag,
//! placed before the command line's own (a later flag overrides an earlier one), and is left
//! out when the flag's environment variable is set, so that the variable wins over the file.
//! A value the file gives is therefore judged exactly as the same value given as a flag.

use std::collections::BTreeSet;
use std::ffi::OsString;
use std::path::Path;

use clap::{ArgAction, Command};

/// Why a settings file cannot be used.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ConfigError {
    /// The file cannot be read.
    #[error("cannot read the config file {path}: {message}")]
    Read {
        /// The file.
        path: String,
        /// What went wrong.
        message: String,
    },
    /// The file is not TOML, or a key or value is not a setting.
    #[error("config file {path}: {message}")]
    Invalid {
        /// The file.
        path: String,
        /// What is wrong, and where.
        message: String,
    },
}

/// Settings a file may not give: they choose the file or what the command does.
const NOT_IN_FILE: [&str; 4] = ["config", "print_config", "help", "version"];

/// The words a settings file stands for, and the keys they came from.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct FileArgs {
    /// Flags and values, e.g. `["--listen", "0.0.0.0:50051", "--reflection"]`.
    pub words: Vec<OsString>,
    /// The keys (argument ids) the file set and that were used.
    pub keys: BTreeSet<String>,
    /// Keys left out because their environment variable is set.
    pub overridden: BTreeSet<String>,
}

/// Reads `path` and turns its settings into the flags of `command`. `env` looks up an
/// environment variable (a key whose flag's variable is set is left out).
///
/// # Errors
/// [`ConfigError`] naming the file and the key: unreadable, not TOML, an unknown key (with the
/// known ones), a value of the wrong kind (a table, an array, a string for a switch).
pub fn file_args(
    path: &Path,
    command: &Command,
    env: &dyn Fn(&str) -> Option<OsString>,
) -> Result<FileArgs, ConfigError> {
    let shown = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|e| ConfigError::Read {
        path: shown.clone(),
        message: e.to_string(),
    })?;
    let invalid = |message: String| ConfigError::Invalid {
        path: shown.clone(),
        message,
    };
    let table: toml::Table = text
        .parse()
        .map_err(|e: toml::de::Error| invalid(e.to_string().trim().replace('\n', " ")))?;
    let settable: Vec<&clap::Arg> = command
        .get_arguments()
        .filter(|a| a.get_long().is_some() && !NOT_IN_FILE.contains(&a.get_id().as_str()))
        .collect();
    let mut out = FileArgs::default();
    for (key, value) in &table {
        let id = key.replace('-', "_");
        let Some(arg) = settable.iter().find(|a| a.get_id().as_str() == id) else {
            let known: Vec<&str> = settable.iter().map(|a| a.get_id().as_str()).collect();
            return Err(invalid(format!(
                "unknown setting '{key}' (settings: {})",
                known.join(", ")
            )));
        };
        let long = format!("--{}", arg.get_long().unwrap_or(id.as_str()));
        if let Some(var) = arg.get_env().and_then(|v| v.to_str())
            && env(var).is_some()
        {
            out.overridden.insert(id);
            continue;
        }
        let switch = matches!(arg.get_action(), ArgAction::SetTrue);
        let words: Vec<String> = match value {
            toml::Value::Boolean(on) if switch => {
                if *on {
                    vec![long]
                } else {
                    Vec::new()
                }
            }
            _ if switch => {
                return Err(invalid(format!(
                    "'{key}' is a switch: give true or false, not {value}"
                )));
            }
            toml::Value::String(s) => vec![long, s.clone()],
            toml::Value::Integer(n) => vec![long, n.to_string()],
            toml::Value::Float(x) => vec![long, x.to_string()],
            other => {
                return Err(invalid(format!(
                    "'{key}' must be a string or a number, not {}",
                    other.type_str()
                )));
            }
        };
        out.words.extend(words.into_iter().map(OsString::from));
        out.keys.insert(id);
    }
    Ok(out)
}

/// Where a setting's value came from, for `--print-config`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Source {
    /// A command-line flag.
    Flag,
    /// An environment variable (its name).
    Env(String),
    /// The config file.
    File,
    /// Nobody gave it.
    Default,
}

impl std::fmt::Display for Source {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Source::Flag => f.write_str("flag"),
            Source::Env(var) => f.write_str(var),
            Source::File => f.write_str("config file"),
            Source::Default => f.write_str("default"),
        }
    }
}

/// The settings as TOML that `--config` reads back: every setting `values` holds (the
/// effective ones, serialised), in `command`'s order, each with where it came from; a setting
/// without a value as a comment.
pub fn render(command: &Command, values: &toml::Table, source: &dyn Fn(&str) -> Source) -> String {
    let mut out = String::from(
        "# reach-server settings in effect (flags over RLGP_* variables over the config file \
         over defaults)\n",
    );
    for arg in command.get_arguments() {
        let id = arg.get_id().as_str();
        if arg.get_long().is_none() || NOT_IN_FILE.contains(&id) {
            continue;
        }
        match values.get(id) {
            Some(v) => out.push_str(&format!("{id} = {v}  # {}\n", source(id))),
            None => out.push_str(&format!("# {id}: not set\n")),
        }
    }
    out
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // a failed unwrap is a failed test
mod tests {
    use super::*;
    use clap::{Arg, value_parser};

    fn command() -> Command {
        Command::new("t")
            .arg(Arg::new("listen").long("listen").env("T_LISTEN"))
            .arg(
                Arg::new("max_nodes")
                    .long("max-nodes")
                    .env("T_MAX_NODES")
                    .value_parser(value_parser!(u64)),
            )
            .arg(
                Arg::new("reflection")
                    .long("reflection")
                    .env("T_REFLECTION")
                    .action(ArgAction::SetTrue),
            )
            .arg(Arg::new("config").long("config"))
    }

    fn args(text: &str, env: &[(&str, &str)]) -> Result<FileArgs, ConfigError> {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("c.toml");
        std::fs::write(&path, text).unwrap();
        let env: Vec<(String, String)> = env
            .iter()
            .map(|(k, v)| ((*k).to_string(), (*v).to_string()))
            .collect();
        file_args(&path, &command(), &|var| {
            env.iter()
                .find(|(k, _)| k == var)
                .map(|(_, v)| OsString::from(v))
        })
    }

    fn words(a: &FileArgs) -> Vec<String> {
        a.words
            .iter()
            .map(|w| w.to_string_lossy().into_owned())
            .collect()
    }

    #[test]
    fn keys_become_flags_and_set_variables_win() {
        let a = args(
            "listen = \"0.0.0.0:1\"\nmax-nodes = 7\nreflection = true\n",
            &[],
        )
        .unwrap();
        assert_eq!(
            words(&a),
            ["--listen", "0.0.0.0:1", "--max-nodes", "7", "--reflection"]
        );
        let a = args("reflection = false\nlisten = \"x\"", &[("T_LISTEN", "y")]).unwrap();
        assert!(words(&a).is_empty(), "{:?}", words(&a));
        assert!(a.overridden.contains("listen"));
    }

    #[test]
    fn what_is_not_a_setting_is_named() {
        for (text, expected) in [
            ("listen = ", "config file"),
            (
                "max_node = 3",
                "unknown setting 'max_node' (settings: listen, max_nodes",
            ),
            ("config = \"other.toml\"", "unknown setting 'config'"),
            ("reflection = \"yes\"", "'reflection' is a switch"),
            (
                "listen = [1, 2]",
                "'listen' must be a string or a number, not array",
            ),
            ("[listen]\nport = 3", "not table"),
        ] {
            let e = args(text, &[]).unwrap_err().to_string();
            assert!(e.contains(expected) && e.contains("c.toml"), "{text}: {e}");
        }
        let e = file_args(Path::new("/nonexistent/c.toml"), &command(), &|_| None)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("cannot read the config file /nonexistent/c.toml"),
            "{e}"
        );
    }

    #[test]
    fn rendered_settings_read_back() {
        let mut values = toml::Table::new();
        values.insert("listen".into(), toml::Value::String("0.0.0.0:1".into()));
        values.insert("reflection".into(), toml::Value::Boolean(true));
        let text = render(&command(), &values, &|id| {
            if id == "listen" {
                Source::Env("T_LISTEN".into())
            } else {
                Source::Default
            }
        });
        assert!(
            text.contains("listen = \"0.0.0.0:1\"  # T_LISTEN"),
            "{text}"
        );
        assert!(text.contains("# max_nodes: not set"), "{text}");
        assert!(!text.contains("config ="), "{text}");
        let back = args(&text, &[]).unwrap();
        assert_eq!(words(&back), ["--listen", "0.0.0.0:1", "--reflection"]);
    }
}
