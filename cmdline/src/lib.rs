//! How every rdb program reads its command line.
//!
//! * [`parse`] instead of `Parser::parse`: clap's derive reads `--phi -10`
//!   as the option `--phi` without a value followed by an unknown flag
//!   `-1`, unless the option allows negative numbers. Every option that
//!   takes a value takes one here, in every subcommand, so a negative value
//!   reaches the option's own check and is refused (or taken) naming the
//!   option, not reported as `unexpected argument '-1' found`. What clap
//!   counts as a negative number: a minus, digits and at most one point
//!   (`-10`, `-0.5`, `-1e3`); `-1e-3`, `-.5`, `-inf` and a list starting
//!   with one (`-2,4`) are still read as flags: write `--phi=-1e-3`.
//! * Value parsers ([`finite`], [`positive`], [`non_negative`],
//!   [`in_range`]) for `f64` options: `nan` and `inf` parse as `f64`, and a
//!   NaN passes every `<`/`>` check written as "refuse if below": these
//!   refuse them at parse time, and clap's message names the option and the
//!   value (`invalid value 'nan' for '--duration <DURATION>': not a finite
//!   number`).

use clap::{Command, CommandFactory, Parser};
use std::ffi::OsString;

/// Every option of `command` and its subcommands that takes a value takes a
/// negative number as that value.
pub fn negative_numbers_are_values(command: Command) -> Command {
    command
        .mut_args(|arg| {
            let takes_values = arg.get_action().takes_values();
            arg.allow_negative_numbers(takes_values)
        })
        .mut_subcommands(negative_numbers_are_values)
}

/// The program's arguments parsed as `P`, negative numbers taken as values;
/// on an error (or `--help`, `--version`) clap prints and exits, as
/// `Parser::parse` does.
pub fn parse<P: Parser>() -> P {
    try_parse_from(std::env::args_os()).unwrap_or_else(|e| e.exit())
}

/// [`parse`] over the given arguments (the first is the program's name),
/// returning clap's error instead of exiting.
pub fn try_parse_from<P, I, T>(args: I) -> Result<P, clap::Error>
where
    P: Parser,
    I: IntoIterator<Item = T>,
    T: Into<OsString> + Clone,
{
    let mut command = negative_numbers_are_values(P::command());
    command
        .try_get_matches_from_mut(args)
        .and_then(|m| P::from_arg_matches(&m))
        // Formatted against the command, so the message has its usage line.
        .map_err(|e| e.format(&mut command))
}

/// A finite number (not NaN, not ±inf).
pub fn finite(s: &str) -> Result<f64, String> {
    let x: f64 = s
        .trim()
        .parse()
        .map_err(|_| format!("not a number: {s:?}"))?;
    if x.is_finite() {
        Ok(x)
    } else {
        Err("not a finite number".to_owned())
    }
}

/// A finite number above zero.
pub fn positive(s: &str) -> Result<f64, String> {
    let x = finite(s)?;
    if x > 0.0 {
        Ok(x)
    } else {
        Err(format!("{x} is not above 0"))
    }
}

/// A finite number, zero or above.
pub fn non_negative(s: &str) -> Result<f64, String> {
    let x = finite(s)?;
    if x >= 0.0 {
        Ok(x)
    } else {
        Err(format!("{x} is below 0"))
    }
}

/// A value parser for a finite number in `(low, high]` (`low` excluded
/// when `low_open`), for clap's `value_parser = in_range(...)`.
pub fn in_range(
    low: f64,
    low_open: bool,
    high: f64,
) -> impl Fn(&str) -> Result<f64, String> + Clone + Send + Sync + 'static {
    move |s| {
        let x = finite(s)?;
        let above_low = if low_open { x > low } else { x >= low };
        if above_low && x <= high {
            Ok(x)
        } else {
            let open = if low_open { '(' } else { '[' };
            Err(format!("{x} is not in {open}{low}, {high}]"))
        }
    }
}

/// `P::command()` checked as clap's debug assertions check it (for a
/// program's unit test).
pub fn assert_command<P: CommandFactory>() {
    negative_numbers_are_values(P::command()).debug_assert();
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::{Parser, Subcommand};

    #[derive(Parser, Debug)]
    struct Cli {
        #[arg(long, value_parser = finite)]
        phi: Option<f64>,
        #[arg(long, value_parser = positive)]
        duration: Option<f64>,
        #[arg(long, value_parser = in_range(0.0, true, 1.0))]
        step: Option<f64>,
        #[arg(long)]
        verbose: bool,
        #[command(subcommand)]
        command: Option<Sub>,
    }

    #[derive(Subcommand, Debug)]
    enum Sub {
        Gen { lengths: Vec<f64> },
    }

    fn parse(args: &[&str]) -> Result<Cli, String> {
        try_parse_from(std::iter::once("prog").chain(args.iter().copied()))
            .map_err(|e| e.to_string())
    }

    #[test]
    fn a_negative_number_is_an_options_value_in_every_subcommand() {
        assert_eq!(parse(&["--phi", "-10"]).unwrap().phi, Some(-10.0));
        assert_eq!(parse(&["--phi", "-0.5"]).unwrap().phi, Some(-0.5));
        match parse(&["gen", "-2", "3"]).unwrap().command {
            Some(Sub::Gen { lengths }) => assert_eq!(lengths, [-2.0, 3.0]),
            other => panic!("{other:?}"),
        }
        // Plain Parser::parse reads it as a flag: what this crate is for.
        let plain = Cli::try_parse_from(["prog", "--phi", "-10"]).unwrap_err();
        assert!(plain.to_string().contains("unexpected argument"), "{plain}");
        // A flag is still a flag.
        assert!(parse(&["--verbose"]).unwrap().verbose);
        assert!(parse(&["-x"])
            .unwrap_err()
            .contains("unexpected argument '-x'"));
    }

    #[test]
    fn a_bad_number_is_refused_naming_the_option_and_the_value() {
        let e = parse(&["--duration", "-1"]).unwrap_err();
        assert!(e.contains("'-1' for '--duration"), "{e}");
        assert!(e.contains("not above 0"), "{e}");
        for bad in ["nan", "NaN", "inf", "infinity"] {
            let e = parse(&["--phi", bad]).unwrap_err();
            assert!(
                e.contains("--phi") && e.contains("not a finite number"),
                "{bad}: {e}"
            );
        }
        // Not a number to clap (nor is -1e-3): a flag `-i`, refused as one.
        assert!(parse(&["--phi", "-inf"]).is_err());
        assert!(parse(&["--phi=-inf"]).unwrap_err().contains("not a finite"));
        let e = parse(&["--phi", "ten"]).unwrap_err();
        assert!(e.contains("not a number: \"ten\""), "{e}");
        for bad in ["0", "1.5", "-0.1"] {
            let e = parse(&["--step", bad]).unwrap_err();
            assert!(e.contains("is not in (0, 1]"), "{bad}: {e}");
        }
        assert_eq!(parse(&["--step", "1"]).unwrap().step, Some(1.0));
        assert_eq!(non_negative("0"), Ok(0.0));
        assert!(non_negative("-1e-9").is_err());
    }

    #[test]
    fn the_command_is_well_formed() {
        assert_command::<Cli>();
    }
}
