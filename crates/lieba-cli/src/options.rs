//! `lieba solve`'s solver flags, made from the library's one list of
//! options (`lieba::option_specs::SPECS`): each spec becomes a flag with its
//! help and default, and the values go through `Options::set`, the function
//! Python uses too. Every bad value — an unknown word, a number out of its
//! range, options that conflict — is a usage error (exit code 2) naming the
//! flag.

use clap::error::ErrorKind;
use clap::{Arg, ArgAction, ArgMatches, Args, Command, FromArgMatches};
use lieba::option_specs::{spec, Kind, Spec, Value, SPECS};
use lieba::Options;

/// The solver options of `lieba solve`.
pub struct SolverArgs {
    pub options: Options,
}

impl Args for SolverArgs {
    fn augment_args(cmd: Command) -> Command {
        SPECS.iter().fold(cmd, |cmd, s| cmd.arg(flag(s)))
    }

    fn augment_args_for_update(cmd: Command) -> Command {
        Self::augment_args(cmd)
    }
}

fn flag(s: &'static Spec) -> Arg {
    let arg = Arg::new(s.name).long(s.flag).help(s.help);
    match s.kind {
        Kind::Switch { .. } => arg.action(ArgAction::SetTrue),
        Kind::Choice(words) => arg
            .value_name(&*Box::leak(s.name.to_uppercase().into_boxed_str()))
            .value_parser(clap::builder::PossibleValuesParser::new(
                words.iter().copied(),
            ))
            .default_value(s.default)
            .hide_possible_values(false),
        Kind::Number | Kind::Count => arg
            .value_name(if s.kind == Kind::Count { "N" } else { "X" })
            .allow_negative_numbers(true)
            .default_value(s.default),
        Kind::Loss => arg.value_name("LOSS").default_value(s.default),
        Kind::List(_) => arg.value_name("LIST").default_value(s.default),
        Kind::Ids => arg.value_name("IDS").default_value(s.default),
    }
}

impl FromArgMatches for SolverArgs {
    fn from_arg_matches(m: &ArgMatches) -> Result<Self, clap::Error> {
        let mut options = Options::default();
        for s in SPECS {
            let value = match s.kind {
                Kind::Switch { cli_sets } if m.get_flag(s.name) => Value::Bool(cli_sets),
                Kind::Switch { .. } => continue,
                _ => match m.get_one::<String>(s.name) {
                    Some(text) => Value::Text(text.clone()),
                    None => continue,
                },
            };
            options.set(s.name, value).map_err(usage)?;
        }
        options.validate().map_err(usage)?;
        Ok(SolverArgs { options })
    }

    fn update_from_arg_matches(&mut self, m: &ArgMatches) -> Result<(), clap::Error> {
        *self = Self::from_arg_matches(m)?;
        Ok(())
    }
}

/// The library's option error in the CLI's words: the flag for the name.
pub fn in_flags(e: &lieba::Error) -> String {
    let f = |name: &str| spec(name).map_or(format!("--{name}"), |s| format!("--{}", s.flag));
    match e {
        lieba::Error::Option {
            name,
            value,
            expected,
        } => format!("{} {value}: expected {expected}", f(name)),
        lieba::Error::Conflict {
            first,
            second,
            reason,
        } => format!("{} and {}: {reason}", f(first), f(second)),
        other => other.to_string(),
    }
}

/// Whether `e` is about an option (a usage error).
pub fn is_usage(e: &lieba::Error) -> bool {
    matches!(
        e,
        lieba::Error::Option { .. }
            | lieba::Error::Conflict { .. }
            | lieba::Error::UnknownOption { .. }
    )
}

fn usage(e: lieba::Error) -> clap::Error {
    clap::Error::raw(ErrorKind::ValueValidation, in_flags(&e))
}
