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

#[cfg(test)]
mod tests {
    use super::*;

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
