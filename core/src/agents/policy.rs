//! The policy file: safetensors holding each layer as PyTorch's `nn.Linear` would
//! (`l{k}.weight` `[out, in]`, `l{k}.bias` `[out]`, f32), with metadata naming the algorithm
//! (`algorithm`: `dqn` or `td3`), the layer widths and output activation (`net`), the DQN's
//! action table or the TD3's action bound (`actions` / `act_high`) and, for an anchored actor,
//! its anchor map (`anchor`, see [`super::td3`]), how many of its last actions it reads
//! (`last_actions`, absent for none), the observation ranges the
//! policy was trained with (`obs_range`), its hyperparameters (`config`) and `provenance`.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::dqn::DqnAgent;
use super::mlp::{Mlp, OutAct};
use super::td3::{self, Td3Agent};
use crate::env::ObsRange;
use crate::model_file::{self, ModelFileError};

/// Format tag in the metadata.
pub const FORMAT: &str = "catheter-policy/1";

/// A trained policy of either kind.
#[derive(Clone, Debug, PartialEq)]
pub enum Policy {
    /// A Q-network over a discrete action table.
    Dqn(DqnAgent),
    /// A deterministic actor.
    Td3(Td3Agent),
}

#[derive(Serialize, Deserialize)]
struct NetMeta {
    sizes: Vec<usize>,
    out: OutAct,
}

/// A policy with what its file says besides the weights.
#[derive(Clone, Debug, PartialEq)]
pub struct PolicyFile {
    /// The policy.
    pub policy: Policy,
    /// The observation ranges it was trained with.
    pub obs_range: ObsRange,
    /// Every metadata entry.
    pub meta: BTreeMap<String, String>,
}

impl Policy {
    /// `dqn` or `td3`.
    pub fn algorithm(&self) -> &'static str {
        match self {
            Policy::Dqn(_) => "dqn",
            Policy::Td3(_) => "td3",
        }
    }
    fn net(&self) -> &Mlp {
        match self {
            Policy::Dqn(a) => &a.q,
            Policy::Td3(a) => &a.actor,
        }
    }
}

/// Serialise `policy` with its observation ranges and extra metadata (`config`, `provenance`).
pub fn to_bytes(policy: &Policy, obs_range: &ObsRange, extra: &[(&str, String)]) -> Vec<u8> {
    let net = policy.net();
    let mut meta = BTreeMap::new();
    meta.insert("format".to_string(), FORMAT.to_string());
    meta.insert("algorithm".to_string(), policy.algorithm().to_string());
    meta.insert("net".to_string(), serde_json::to_string(&NetMeta { sizes: net.sizes.clone(), out: net.out }).expect("json"));
    meta.insert("obs_range".to_string(), serde_json::to_string(obs_range).expect("json"));
    match policy {
        Policy::Dqn(a) => meta.insert("actions".to_string(), serde_json::to_string(&a.actions).expect("json")),
        Policy::Td3(a) => {
            if let Some(m) = &a.anchor {
                meta.insert("anchor".to_string(), serde_json::to_string(m).expect("json"));
            }
            if a.last_actions > 0 {
                meta.insert("last_actions".to_string(), a.last_actions.to_string());
            }
            meta.insert("act_high".to_string(), serde_json::to_string(&a.act_high).expect("json"))
        }
    };
    for (k, v) in extra {
        meta.insert(k.to_string(), v.clone());
    }
    let mut tensors = Vec::new();
    let mut o = 0;
    for (l, w) in net.sizes.windows(2).enumerate() {
        let (nin, nout) = (w[0], w[1]);
        // Stored [in, out]; PyTorch's Linear weight is [out, in].
        let mut wt = Vec::with_capacity(nin * nout * 4);
        for r in 0..nout {
            for c in 0..nin {
                wt.extend_from_slice(&net.params[o + c * nout + r].to_le_bytes());
            }
        }
        o += nin * nout;
        let b: Vec<u8> = net.params[o..o + nout].iter().flat_map(|v| v.to_le_bytes()).collect();
        o += nout;
        tensors.push((format!("l{l}.weight"), vec![nout, nin], wt));
        tensors.push((format!("l{l}.bias"), vec![nout], b));
    }
    tensors.sort_by(|a, b| a.0.cmp(&b.0));
    crate::surrogate::weights::serialize_f32(&tensors, &meta)
}

/// The metadata entry `key`, which a policy file must have.
fn meta_entry<'a>(meta: &'a BTreeMap<String, String>, key: &str) -> Result<&'a String, ModelFileError> {
    meta.get(key).ok_or_else(|| ModelFileError::MissingMeta { key: key.into(), hint: " (not a policy file?)".into() })
}

/// The metadata entry `key`, read as JSON.
fn meta_json<T: serde::de::DeserializeOwned>(meta: &BTreeMap<String, String>, key: &str) -> Result<T, ModelFileError> {
    serde_json::from_str(meta_entry(meta, key)?).map_err(|e| ModelFileError::bad_meta(key, e))
}

/// Read a policy file; errors name the key or tensor at fault.
pub fn from_bytes(bytes: &[u8]) -> Result<PolicyFile, ModelFileError> {
    let (st, meta) = model_file::open(bytes)?;
    let meta: BTreeMap<String, String> = meta.into_iter().collect();
    let get = |k: &str| meta_entry(&meta, k);
    if get("format")? != FORMAT {
        return Err(ModelFileError::bad_meta("format", format!("is '{}', expected '{FORMAT}'", get("format")?)));
    }
    let net: NetMeta = meta_json(&meta, "net")?;
    let obs_range: ObsRange = meta_json(&meta, "obs_range")?;
    let mut params = Vec::new();
    for (l, w) in net.sizes.windows(2).enumerate() {
        let (nin, nout) = (w[0], w[1]);
        let wt = model_file::read_f32(&st, &format!("l{l}.weight"), &[nout, nin])?;
        for c in 0..nin {
            for r in 0..nout {
                params.push(wt[r * nin + c]);
            }
        }
        params.extend(model_file::read_f32(&st, &format!("l{l}.bias"), &[nout])?);
    }
    let mlp = Mlp { sizes: net.sizes, out: net.out, params };
    let out_dim = *mlp.sizes.last().ok_or_else(|| ModelFileError::bad_meta("net", "has no sizes"))?;
    let policy = match get("algorithm")?.as_str() {
        "dqn" => {
            let actions: Vec<Vec<f32>> = meta_json(&meta, "actions")?;
            if actions.len() != out_dim {
                return Err(ModelFileError::bad_meta("actions", format!("lists {} actions, the network has {out_dim} outputs", actions.len())));
            }
            Policy::Dqn(DqnAgent { q: mlp, actions })
        }
        "td3" => {
            let act_high: Vec<f32> = meta_json(&meta, "act_high")?;
            if act_high.len() != out_dim {
                return Err(ModelFileError::bad_meta("act_high", format!("has {} entries, the network has {out_dim} outputs", act_high.len())));
            }
            let anchor: Option<Vec<usize>> = meta.get("anchor").map(|_| meta_json(&meta, "anchor")).transpose()?;
            if let Some(m) = &anchor {
                td3::check_anchor(m, &mlp).map_err(|e| ModelFileError::bad_meta("anchor", e))?;
            }
            let last_actions: usize =
                meta.get("last_actions").map(|v| v.parse()).transpose().map_err(|e| ModelFileError::bad_meta("last_actions", e))?.unwrap_or(0);
            Policy::Td3(Td3Agent::new(mlp, act_high, anchor).with_last_actions(last_actions))
        }
        other => return Err(ModelFileError::bad_meta("algorithm", format!("is '{other}', expected dqn or td3"))),
    };
    Ok(PolicyFile { policy, obs_range, meta })
}
