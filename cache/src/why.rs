//! Why must a target rerun? A pure diff between the key description recorded last time for a label
//! and the one the caller would compute now, plus the store-side reasons (never computed, entry
//! collected, outputs missing or corrupt) that `Store::why` adds. Printing is `Display`, separate.

use std::collections::BTreeSet;
use std::fmt;

use serde::Serialize;

use crate::digest::{ActionKey, Digest};
use crate::key::KeyDescription;
use crate::params::ParamValue;

/// One reason a target is not up to date.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(tag = "reason", rename_all = "snake_case")]
pub enum DirtyReason {
    /// Nothing was ever recorded under this label.
    NeverComputed {
        label: String,
    },
    StageRenamed {
        old: String,
        new: String,
    },
    VersionChanged {
        old: u32,
        new: u32,
    },
    ParamChanged {
        name: String,
        old: ParamValue,
        new: ParamValue,
    },
    ParamAdded {
        name: String,
        value: ParamValue,
    },
    ParamRemoved {
        name: String,
        old: ParamValue,
    },
    InputChanged {
        name: String,
        old: Digest,
        new: Digest,
    },
    InputAdded {
        name: String,
        digest: Digest,
    },
    InputRemoved {
        name: String,
        old: Digest,
    },
    /// Same key as last time, but its entry is gone (collected by gc, or removed by repair).
    EntryMissing {
        key: ActionKey,
    },
    /// Same key, but the entry's manifest is unreadable (it was quarantined).
    ManifestCorrupt {
        key: ActionKey,
        detail: String,
    },
    /// Same key, but an output blob is gone.
    OutputMissing {
        output: String,
        digest: Digest,
    },
    /// Same key, but an output blob failed its check (it was quarantined).
    OutputCorrupt {
        output: String,
        digest: Digest,
        detail: String,
    },
}

impl fmt::Display for DirtyReason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        use DirtyReason::*;
        match self {
            NeverComputed { label } => write!(f, "`{label}` was never computed"),
            StageRenamed { old, new } => write!(f, "stage renamed {old} → {new}"),
            VersionChanged { old, new } => write!(f, "stage version changed {old} → {new}"),
            ParamChanged { name, old, new } => {
                write!(f, "parameter `{name}` changed {old} → {new}")
            }
            ParamAdded { name, value } => write!(f, "parameter `{name}` added (= {value})"),
            ParamRemoved { name, old } => write!(f, "parameter `{name}` removed (was {old})"),
            InputChanged { name, old, new } => write!(
                f,
                "input `{name}` changed {} → {}",
                &old.to_hex()[..12],
                &new.to_hex()[..12]
            ),
            InputAdded { name, digest } => {
                write!(f, "input `{name}` added ({})", &digest.to_hex()[..12])
            }
            InputRemoved { name, old } => {
                write!(f, "input `{name}` removed (was {})", &old.to_hex()[..12])
            }
            EntryMissing { key } => write!(
                f,
                "same key {} as last time, but its entry is no longer in the store",
                &key.to_hex()[..12]
            ),
            ManifestCorrupt { key, detail } => write!(
                f,
                "entry {} is corrupt and was quarantined: {detail}",
                &key.to_hex()[..12]
            ),
            OutputMissing { output, digest } => write!(
                f,
                "output `{output}` ({}) is missing from the store",
                &digest.to_hex()[..12]
            ),
            OutputCorrupt {
                output,
                digest,
                detail,
            } => write!(
                f,
                "output `{output}` ({}) is corrupt and was quarantined: {detail}",
                &digest.to_hex()[..12]
            ),
        }
    }
}

/// The differences between what was computed (`old`) and what is asked for (`new`), in a fixed order:
/// stage, version, parameters by name, inputs by name. Empty when the keys are equal.
pub fn diff(old: &KeyDescription, new: &KeyDescription) -> Vec<DirtyReason> {
    let mut out = Vec::new();
    if old.stage != new.stage {
        out.push(DirtyReason::StageRenamed {
            old: old.stage.clone(),
            new: new.stage.clone(),
        });
    }
    if old.version != new.version {
        out.push(DirtyReason::VersionChanged {
            old: old.version,
            new: new.version,
        });
    }
    let names: BTreeSet<&String> = old.params.keys().chain(new.params.keys()).collect();
    for name in names {
        match (old.params.get(name), new.params.get(name)) {
            (Some(a), Some(b)) if a != b => out.push(DirtyReason::ParamChanged {
                name: name.clone(),
                old: a.clone(),
                new: b.clone(),
            }),
            (Some(a), None) => out.push(DirtyReason::ParamRemoved {
                name: name.clone(),
                old: a.clone(),
            }),
            (None, Some(b)) => out.push(DirtyReason::ParamAdded {
                name: name.clone(),
                value: b.clone(),
            }),
            _ => {}
        }
    }
    let names: BTreeSet<&String> = old.inputs.keys().chain(new.inputs.keys()).collect();
    for name in names {
        match (old.inputs.get(name), new.inputs.get(name)) {
            (Some(a), Some(b)) if a != b => out.push(DirtyReason::InputChanged {
                name: name.clone(),
                old: *a,
                new: *b,
            }),
            (Some(a), None) => out.push(DirtyReason::InputRemoved {
                name: name.clone(),
                old: *a,
            }),
            (None, Some(b)) => out.push(DirtyReason::InputAdded {
                name: name.clone(),
                digest: *b,
            }),
            _ => {}
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::Params;

    fn desc(alpha: f64, version: u32, mesh: &[u8]) -> KeyDescription {
        let p: Params = [
            ("refine.alpha".to_string(), ParamValue::Float(alpha)),
            ("k".to_string(), ParamValue::Int(30)),
        ]
        .into();
        KeyDescription::new("refine", version, p).input("mesh", Digest::of_bytes(mesh))
    }

    #[test]
    fn identical_descriptions_have_no_reasons() {
        assert!(diff(&desc(0.3, 1, b"m"), &desc(0.3, 1, b"m")).is_empty());
    }

    #[test]
    fn names_parameter_version_and_input_changes() {
        let old = desc(0.3, 1, b"m");
        let mut new = desc(0.4, 2, b"m2");
        new.params.remove("k");
        new.params
            .insert("refine.beta".into(), ParamValue::Bool(true));
        let r = diff(&old, &new);
        assert_eq!(
            r,
            vec![
                DirtyReason::VersionChanged { old: 1, new: 2 },
                DirtyReason::ParamRemoved {
                    name: "k".into(),
                    old: ParamValue::Int(30)
                },
                DirtyReason::ParamChanged {
                    name: "refine.alpha".into(),
                    old: ParamValue::Float(0.3),
                    new: ParamValue::Float(0.4)
                },
                DirtyReason::ParamAdded {
                    name: "refine.beta".into(),
                    value: ParamValue::Bool(true)
                },
                DirtyReason::InputChanged {
                    name: "mesh".into(),
                    old: Digest::of_bytes(b"m"),
                    new: Digest::of_bytes(b"m2")
                },
            ]
        );
        assert_eq!(
            r[2].to_string(),
            "parameter `refine.alpha` changed 0.3 → 0.4"
        );
        assert_eq!(r[0].to_string(), "stage version changed 1 → 2");
    }
}
