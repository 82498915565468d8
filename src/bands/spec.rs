//! Band specs: `NAME=SPEC` where SPEC is `1-2`, `3-30`, `5`, `approx`, or a
//! `+`-joined list of those (`31-32+approx`).

use std::fmt;

/// A band: the detail levels it sums (ascending, no repeats) and whether it
/// includes the final approximation.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Band {
    pub name: String,
    pub levels: Vec<u32>,
    pub approx: bool,
}

impl Band {
    /// The spec in canonical form (`1-2+approx`).
    pub fn spec(&self) -> String {
        let mut parts = Vec::new();
        let mut i = 0;
        while i < self.levels.len() {
            let a = self.levels[i];
            let mut b = a;
            while i + 1 < self.levels.len() && self.levels[i + 1] == b + 1 {
                i += 1;
                b += 1;
            }
            parts.push(if a == b {
                a.to_string()
            } else {
                format!("{a}-{b}")
            });
            i += 1;
        }
        if self.approx {
            parts.push("approx".into());
        }
        parts.join("+")
    }
}

impl fmt::Display for Band {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}={}", self.name, self.spec())
    }
}

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SpecError {
    #[error("band `{arg}`: {msg}")]
    Malformed { arg: String, msg: String },
    #[error("band name `{0}` given twice")]
    Duplicate(String),
    #[error(
        "band `{arg}`: level {level} is not decomposed (the store has levels 1..={have}); run decompose with --levels {level} or more"
    )]
    NotDecomposed { arg: String, level: u32, have: u32 },
}

/// Parses one `NAME=SPEC` argument; levels are checked against `have` later.
pub fn parse_band(arg: &str) -> Result<Band, SpecError> {
    let bad = |msg: &str| SpecError::Malformed {
        arg: arg.to_string(),
        msg: msg.to_string(),
    };
    let (name, spec) = arg
        .split_once('=')
        .ok_or_else(|| bad("expected NAME=SPEC, e.g. roughness=1-2"))?;
    let name = name.trim();
    if name.is_empty() {
        return Err(bad("empty band name"));
    }
    if !name
        .chars()
        .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
    {
        return Err(bad(
            "band names may use letters, digits, '_' and '-' only (the name becomes a file name)",
        ));
    }
    let spec = spec.trim();
    if spec.is_empty() {
        return Err(bad(
            "empty SPEC; expected e.g. 1-2, 5, approx or 31-32+approx",
        ));
    }
    let mut levels = Vec::new();
    let mut approx = false;
    for part in spec.split('+') {
        let part = part.trim();
        if part.is_empty() {
            return Err(bad("empty part in a `+` list"));
        }
        if part == "approx" {
            if approx {
                return Err(bad("`approx` appears twice"));
            }
            approx = true;
            continue;
        }
        let (a, b) = match part.split_once('-') {
            Some((a, b)) => (a.trim(), b.trim()),
            None => (part, part),
        };
        let parse = |s: &str| -> Result<u32, SpecError> {
            s.parse::<u32>().map_err(|_| {
                bad(&format!(
                    "`{part}` is not a level, a range like 3-30, or `approx`"
                ))
            })
        };
        let (a, b) = (parse(a)?, parse(b)?);
        if a == 0 {
            return Err(bad("levels are numbered from 1"));
        }
        if b < a {
            return Err(bad(&format!("range `{part}` is backwards")));
        }
        for l in a..=b {
            if levels.contains(&l) {
                return Err(bad(&format!(
                    "level {l} appears twice in this band (parts overlap)"
                )));
            }
            levels.push(l);
        }
    }
    levels.sort_unstable();
    Ok(Band {
        name: name.to_string(),
        levels,
        approx,
    })
}

/// The paper's split for `n` levels: roughness = 1–2, waviness = 3–(n−2),
/// form = the approximation. For small `n` the bands shrink sensibly.
pub fn default_bands(n: u32) -> Vec<Band> {
    let mut out = vec![Band {
        name: "roughness".into(),
        levels: (1..=n.min(2)).collect(),
        approx: false,
    }];
    if n >= 5 {
        out.push(Band {
            name: "waviness".into(),
            levels: (3..=n - 2).collect(),
            approx: false,
        });
    } else if n >= 3 {
        out.push(Band {
            name: "waviness".into(),
            levels: (3..=n).collect(),
            approx: false,
        });
    }
    out.push(Band {
        name: "form".into(),
        levels: Vec::new(),
        approx: true,
    });
    out
}

/// Parses all arguments (or the defaults when none), rejects duplicates and
/// levels beyond `have`, and returns the bands and the levels no band uses.
pub fn resolve_bands(args: &[String], have: u32) -> Result<(Vec<Band>, Vec<u32>), SpecError> {
    let bands = if args.is_empty() {
        default_bands(have)
    } else {
        args.iter()
            .map(|a| parse_band(a))
            .collect::<Result<Vec<_>, _>>()?
    };
    for (i, b) in bands.iter().enumerate() {
        if bands[..i].iter().any(|o| o.name == b.name) {
            return Err(SpecError::Duplicate(b.name.clone()));
        }
        if let Some(&l) = b.levels.iter().find(|&&l| l > have) {
            return Err(SpecError::NotDecomposed {
                arg: b.to_string(),
                level: l,
                have,
            });
        }
    }
    let unused = (1..=have)
        .filter(|l| !bands.iter().any(|b| b.levels.contains(l)))
        .collect();
    Ok((bands, unused))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_the_forms_of_the_contract() {
        let b = parse_band("w=31-32+approx").unwrap();
        assert_eq!((b.levels.clone(), b.approx), (vec![31, 32], true));
        assert_eq!(b.spec(), "31-32+approx");
        assert_eq!(parse_band("r=5").unwrap().levels, vec![5]);
        assert_eq!(parse_band("r=1-3+7").unwrap().spec(), "1-3+7");
        assert_eq!(parse_band("f=approx").unwrap().levels, Vec::<u32>::new());
    }

    #[test]
    fn rejects_bad_specs() {
        for bad in [
            "r",
            "=1-2",
            "r=",
            "r=1-3+2-4",
            "r=0",
            "r=3-1",
            "r=x",
            "r=1++2",
            "r/x=1",
            "r=approx+approx",
        ] {
            assert!(parse_band(bad).is_err(), "{bad} accepted");
        }
        let e = resolve_bands(&["a=1".into(), "a=2".into()], 4).unwrap_err();
        assert_eq!(e, SpecError::Duplicate("a".into()));
        let e = resolve_bands(&["a=1-9".into()], 4).unwrap_err().to_string();
        assert!(e.contains("level 5 is not decomposed"), "{e}");
    }

    #[test]
    fn default_split_is_the_papers_and_reports_unused_levels() {
        let (b, unused) = resolve_bands(&[], 32).unwrap();
        assert_eq!(
            b.iter().map(|b| b.to_string()).collect::<Vec<_>>(),
            ["roughness=1-2", "waviness=3-30", "form=approx"]
        );
        assert_eq!(unused, vec![31, 32]);
        let (_, unused) = resolve_bands(&["a=1-2".into(), "b=2-3".into()], 4).unwrap();
        assert_eq!(unused, vec![4]);
    }
}
