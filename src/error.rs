//! Bad input found after parsing: a command-line value or a results folder
//! that does not fit. The command line maps it to exit code 2.

/// Bad input (exit code 2); the message names the value and the fix.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct InputError(pub String);

/// ` (did you mean `K_b`?)` for a word a letter or two off one of
/// `candidates` (`Kb`, `kk`, `absmax`), else nothing: the nearest by
/// Damerau-Levenshtein distance, at most 2 and under half the word.
pub fn did_you_mean<'a>(word: &str, candidates: impl IntoIterator<Item = &'a str>) -> String {
    candidates
        .into_iter()
        .map(|n| (strsim::damerau_levenshtein(word, n), n))
        .filter(|(d, n)| *d <= 2 && *d < n.len().max(word.len()) / 2 + 1 && *n != word)
        .min_by_key(|(d, _)| *d)
        .map(|(_, n)| format!(" (did you mean `{n}`?)"))
        .unwrap_or_default()
}

/// A serde_json message for a key of a study, fit or optimisation file,
/// made to name the fix: `expected value` (a NaN, an Infinity or a stray
/// comma, which JSON does not have) says so; an unknown variant gets its
/// nearest spelling; an objective's `agg` does not offer `exceedance`
/// (a constraint's).
pub fn json_message(path: &str, msg: &str) -> String {
    if msg.starts_with("expected value") {
        return format!("{msg}: JSON has no NaN or Infinity (and no trailing comma); give a number there");
    }
    if let Some(rest) = msg.strip_prefix("unknown variant `") {
        let (word, tail) = rest.split_once('`').unwrap_or((rest, ""));
        let variants: Vec<&str> = tail.split('`').skip(1).step_by(2).collect();
        let variants: Vec<&str> = if path.ends_with("objective.agg") {
            variants.into_iter().filter(|v| *v != "exceedance").collect()
        } else {
            variants
        };
        // An aggregate by its meaning: the largest is the worst.
        let hint = match (word, path.ends_with("agg")) {
            ("max", true) if variants.contains(&"worst") => " (the largest is `worst`)".to_string(),
            ("min", true) if variants.contains(&"best") => " (the smallest is `best`)".to_string(),
            _ => did_you_mean(word, variants.iter().copied()),
        };
        let list = variants.iter().map(|v| format!("`{v}`")).collect::<Vec<_>>().join(", ");
        let extra =
            if path.ends_with("objective.agg") { " (`exceedance`, a share of cases, is for constraints)" } else { "" };
        return format!("unknown `{word}`{hint}; expected one of {list}{extra}");
    }
    msg.to_string()
}

#[cfg(test)]
mod tests {
    #[test]
    fn a_near_miss_is_suggested_and_a_far_one_is_not() {
        let fields = ["k", "zeta", "K_b", "abs_max", "gamma_exit"];
        assert_eq!(super::did_you_mean("Kb", fields), " (did you mean `K_b`?)");
        assert_eq!(super::did_you_mean("absmax", fields), " (did you mean `abs_max`?)");
        assert_eq!(super::did_you_mean("zeat", fields), " (did you mean `zeta`?)");
        assert_eq!(super::did_you_mean("pressure", fields), "");
    }
}
