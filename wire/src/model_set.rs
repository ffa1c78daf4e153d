//! A model set's identity: the content hash that the bridge's `hello` and the share links
//! carry, so a front end knows whether it holds the models a run used.

/// A model set's content hash: FNV-1a over `bytes`, as 16 lowercase hex digits.
pub fn model_set_hash(bytes: &[u8]) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= b as u64;
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    format!("{h:016x}")
}

/// What of a weight file decides how its model behaves: the safetensors header without the
/// `provenance` metadata (where and how long it trained), then the tensors. Two trainings of
/// the same logs with the same seed give the same bytes here, wherever the logs lay. A file
/// that is not safetensors counts whole.
fn behaviour_bytes(file: &[u8]) -> Vec<u8> {
    let parsed = file.get(..8).and_then(|n| {
        let n = usize::try_from(u64::from_le_bytes(n.try_into().ok()?)).ok()?;
        let header = file.get(8..8usize.checked_add(n)?)?;
        let mut h: serde_json::Value = serde_json::from_slice(header).ok()?;
        if let Some(m) = h.get_mut("__metadata__").and_then(|m| m.as_object_mut()) {
            m.remove("provenance");
        }
        Some([serde_json::to_vec(&h).ok()?.as_slice(), &file[8 + n..]].concat())
    });
    parsed.unwrap_or_else(|| file.to_vec())
}

/// The content hash of a set's three weight files (the surrogate's, DQN's and TD3's):
/// [`model_set_hash`] of their behaviour bytes (above), each after its length.
pub fn model_set_hash_of(lstm: &[u8], dqn: &[u8], td3: &[u8]) -> String {
    let mut all = Vec::new();
    for f in [lstm, dqn, td3] {
        let b = behaviour_bytes(f);
        all.extend_from_slice(&(b.len() as u64).to_le_bytes());
        all.extend_from_slice(&b);
    }
    model_set_hash(&all)
}

/// A model set's content hash ([`model_set_hash_of`] of its three weight files): 16 lowercase
/// hex digits, what a share link's `models=`, the bridge's `hello` and a set's `manifest.json`
/// (`set_hash`) carry.
#[derive(Clone, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(try_from = "String", into = "String")]
pub struct SetHash(String);

impl SetHash {
    /// The hash of a set's three weight files (the surrogate's, DQN's and TD3's).
    pub fn of(lstm: &[u8], dqn: &[u8], td3: &[u8]) -> SetHash {
        SetHash(model_set_hash_of(lstm, dqn, td3))
    }

    /// Its 16 hex digits.
    pub fn as_str(&self) -> &str {
        &self.0
    }
}

impl TryFrom<String> for SetHash {
    type Error = String;
    fn try_from(s: String) -> Result<Self, String> {
        if s.len() == 16 && s.bytes().all(|b| b.is_ascii_digit() || (b'a'..=b'f').contains(&b)) {
            Ok(SetHash(s))
        } else {
            Err(format!("'{s}' is not a model set's hash (16 lowercase hex digits)"))
        }
    }
}

impl From<SetHash> for String {
    fn from(h: SetHash) -> String {
        h.0
    }
}

impl std::fmt::Display for SetHash {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

/// What front ends read of a model set's `manifest.json` (`catheter train set` writes it): the
/// set's hash. The rest (how each model was made and what it measured) is for people.
#[derive(Clone, Debug, PartialEq, serde::Deserialize)]
pub struct Manifest {
    /// The hash of the weight files the set was made with; absent in the shipped set's.
    #[serde(default)]
    pub set_hash: Option<SetHash>,
}

/// Why a model set's manifest does not vouch for its files.
#[derive(Clone, Debug, PartialEq)]
pub enum ManifestError {
    /// Not JSON, or a `set_hash` that is no hash.
    Unreadable(String),
    /// No `set_hash`: not a set `catheter train set` made.
    NoHash,
    /// The files hash to something else than the manifest says.
    Mismatch {
        /// The manifest's.
        manifest: SetHash,
        /// The files'.
        files: SetHash,
    },
}

impl std::fmt::Display for ManifestError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ManifestError::Unreadable(e) => write!(f, "manifest.json: {e}"),
            ManifestError::NoHash => f.write_str("manifest.json has no set_hash (make the set with `catheter train set`)"),
            ManifestError::Mismatch { manifest, files } => {
                write!(f, "manifest.json says set_hash {manifest}, the weight files hash to {files}: the set was changed after `catheter train set` made it")
            }
        }
    }
}

impl std::error::Error for ManifestError {}

impl Manifest {
    /// Read a `manifest.json`.
    pub fn parse(bytes: &[u8]) -> Result<Manifest, ManifestError> {
        serde_json::from_slice(bytes).map_err(|e| ManifestError::Unreadable(e.to_string()))
    }

    /// Whether weight files that hash to `files` are the set this manifest describes: the
    /// hash back if they are.
    pub fn vouch(&self, files: SetHash) -> Result<SetHash, ManifestError> {
        match &self.set_hash {
            Some(h) if *h == files => Ok(files),
            Some(h) => Err(ManifestError::Mismatch { manifest: h.clone(), files }),
            None => Err(ManifestError::NoHash),
        }
    }
}

/// The options the shipped DQN is trained with beyond its seed, in `cargo xtask train-all` and
/// `catheter train set` alike (`models/manifest.json` records the whole command).
pub const SHIPPED_DQN_ARGS: &[&str] = &["--double", "--steps", "150000"];

/// The options the shipped TD3 is trained with beyond its seed ([`SHIPPED_DQN_ARGS`]).
pub const SHIPPED_TD3_ARGS: &[&str] = &["--anchor-goal"];

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_manifest_vouches_for_its_files_and_names_what_is_wrong() {
        let (a, b) = (SetHash::of(b"l", b"d", b"t"), SetHash::of(b"l", b"d", b"T"));
        let m = Manifest::parse(format!(r#"{{"set_hash": "{a}", "lstm": {{"epochs": 3}}}}"#).as_bytes()).unwrap();
        assert_eq!(m.vouch(a.clone()), Ok(a.clone()));
        assert_eq!(m.vouch(b.clone()), Err(ManifestError::Mismatch { manifest: a.clone(), files: b.clone() }));
        assert!(m.vouch(b).unwrap_err().to_string().contains("the set was changed"));
        assert_eq!(Manifest::parse(b"{}").unwrap().vouch(a.clone()), Err(ManifestError::NoHash));
        assert!(matches!(Manifest::parse(b"{\"set_hash\": \"xyz\"}"), Err(ManifestError::Unreadable(e)) if e.contains("not a model set's hash")));
        assert!(matches!(Manifest::parse(b"not json"), Err(ManifestError::Unreadable(_))));
        assert_eq!(serde_json::to_string(&a).unwrap(), format!("\"{a}\""));
    }

    /// A one-tensor safetensors file.
    fn file(provenance: &str, net: &str, w: f32) -> Vec<u8> {
        let h = format!(r#"{{"__metadata__":{{"provenance":"{provenance}","net":"{net}"}},"w":{{"dtype":"F32","shape":[1],"data_offsets":[0,4]}}}}"#);
        [(h.len() as u64).to_le_bytes().as_slice(), h.as_bytes(), &w.to_le_bytes()].concat()
    }

    #[test]
    fn a_sets_hash_is_of_its_behaviour_not_of_where_or_how_long_it_trained() {
        let (a, b) = (file("wall_s 0.32, data /tmp/a", "h64", 1.0), file("wall_s 0.42, data /srv/b", "h64", 1.0));
        assert_ne!(a, b);
        assert_eq!(model_set_hash_of(&a, &a, &a), model_set_hash_of(&b, &b, &b));
        assert_ne!(model_set_hash_of(&a, &a, &a), model_set_hash_of(&a, &a, &file("wall_s 0.32, data /tmp/a", "h32", 1.0)));
        assert_ne!(model_set_hash_of(&a, &a, &a), model_set_hash_of(&a, &a, &file("wall_s 0.32, data /tmp/a", "h64", 1.5)));
        // Which file is which counts.
        let c = file("", "h64", 2.0);
        assert_ne!(model_set_hash_of(&a, &c, &a), model_set_hash_of(&c, &a, &a));
    }
}
