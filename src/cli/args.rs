//! Parsing of numeric command-line values, with messages that name the argument.

use anyhow::{Context, bail};

/// Parses `a,b,c` into finite numbers.
pub fn numbers(arg: &str, text: &str) -> anyhow::Result<Vec<f64>> {
    text.split(',')
        .map(|s| s.trim())
        .enumerate()
        .map(|(i, s)| {
            let v: f64 = s
                .parse()
                .with_context(|| format!("{arg}: value {} ({s:?}) is not a number", i + 1))?;
            if !v.is_finite() {
                bail!("{arg}: value {} ({s}) is not finite", i + 1);
            }
            Ok(v)
        })
        .collect()
}

/// Parses exactly `n` numbers.
pub fn numbers_n(arg: &str, text: &str, n: usize, layout: &str) -> anyhow::Result<Vec<f64>> {
    let v = numbers(arg, text)?;
    if v.len() != n {
        bail!("{arg}: expected {n} numbers ({layout}), got {}", v.len());
    }
    Ok(v)
}
