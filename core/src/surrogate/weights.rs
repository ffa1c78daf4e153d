//! The model file: safetensors with PyTorch's names and layout for
//! `nn.LSTM(3, 64, num_layers=2, batch_first=True)` followed by `nn.Linear(64, 2)`:
//! `lstm.weight_ih_l{k}` `[4H, in]`, `lstm.weight_hh_l{k}` `[4H, H]`, `lstm.bias_ih_l{k}`,
//! `lstm.bias_hh_l{k}` `[4H]` (gate order i, f, g, o), `fc.weight` `[2, H]`, `fc.bias` `[2]`,
//! all f32 little-endian. The metadata holds the scaling (`scaling`, JSON), and optionally the
//! network config (`net`) and how the model was made (`provenance`), so the same file is the
//! shipped model, the export for PyTorch, and what a PyTorch-trained model is imported from.

use std::collections::{BTreeMap, HashMap};

use super::params::{LayerParams, NetConfig, NetParams};
use super::{Scaling, Surrogate};
use crate::model_file::{self, ModelFileError};

/// Format tag in the metadata.
pub const FORMAT: &str = "catheter-lstm/1";

/// Serialise a surrogate; `extra` metadata (e.g. `provenance`) is added beside the scaling.
/// The bytes depend only on the weights and the metadata (keys and tensors in name order).
pub fn to_bytes(s: &Surrogate, net_cfg: Option<&NetConfig>, extra: &[(&str, String)]) -> Vec<u8> {
    let mut meta = BTreeMap::new();
    meta.insert("format".to_string(), FORMAT.to_string());
    meta.insert("scaling".to_string(), serde_json::to_string(&s.scaling).expect("scaling serialises"));
    if let Some(c) = net_cfg {
        meta.insert("net".to_string(), serde_json::to_string(c).expect("config serialises"));
    }
    if !s.calibration.is_empty() {
        meta.insert("calibration".to_string(), serde_json::to_string(&s.calibration).expect("calibration serialises"));
    }
    for (k, v) in extra {
        meta.insert(k.to_string(), v.clone());
    }
    let mut tensors: Vec<(String, Vec<usize>, Vec<u8>)> =
        s.params().named().into_iter().map(|(name, shape, v)| (name, shape, v.iter().flat_map(|x| x.to_le_bytes()).collect())).collect();
    tensors.sort_by(|a, b| a.0.cmp(&b.0));
    serialize_f32(&tensors, &meta)
}

/// The safetensors layout: an 8-byte little-endian header length, a JSON header (padded with
/// spaces to a multiple of 8) mapping each name to dtype, shape and byte offsets, then the data.
pub(crate) fn serialize_f32(tensors: &[(String, Vec<usize>, Vec<u8>)], meta: &BTreeMap<String, String>) -> Vec<u8> {
    let mut header = serde_json::Map::new();
    header.insert("__metadata__".into(), serde_json::to_value(meta).expect("strings"));
    let mut offset = 0usize;
    for (name, shape, bytes) in tensors {
        header.insert(name.clone(), serde_json::json!({"dtype": "F32", "shape": shape, "data_offsets": [offset, offset + bytes.len()]}));
        offset += bytes.len();
    }
    let mut h = serde_json::to_string(&header).expect("header").into_bytes();
    h.resize(h.len().next_multiple_of(8), b' ');
    let mut out = Vec::with_capacity(8 + h.len() + offset);
    out.extend_from_slice(&(h.len() as u64).to_le_bytes());
    out.extend_from_slice(&h);
    for (_, _, bytes) in tensors {
        out.extend_from_slice(bytes);
    }
    out
}

/// What a model file holds besides the weights.
#[derive(Clone, Debug, Default)]
pub struct FileMeta {
    /// All metadata entries.
    pub entries: HashMap<String, String>,
}

impl FileMeta {
    /// The model's own error on its own rig: the validation RMSE (mm) its training recorded
    /// in `provenance` (`best_val_rmse_mm`), if the file says.
    pub fn own_rmse_mm(&self) -> Option<f64> {
        let p: serde_json::Value = serde_json::from_str(self.entries.get("provenance")?).ok()?;
        p["best_val_rmse_mm"].as_f64().filter(|v| v.is_finite() && *v > 0.0)
    }
}

/// Read a model file. The scaling comes from the metadata unless `scaling` is given (a
/// PyTorch-made file may not carry it). Errors name the tensor or key at fault.
pub fn from_bytes(bytes: &[u8], scaling: Option<Scaling>) -> Result<(Surrogate, FileMeta), ModelFileError> {
    let (st, entries) = model_file::open(bytes)?;
    let wih0 = st.tensor("lstm.weight_ih_l0").map_err(|_| ModelFileError::MissingTensor("lstm.weight_ih_l0".into()))?;
    let (h4, inputs) = match wih0.shape() {
        [a, b] if a % 4 == 0 => (*a, *b),
        s => return Err(ModelFileError::Structure(format!("tensor 'lstm.weight_ih_l0' has shape {s:?}, expected [4H, inputs]"))),
    };
    let h = h4 / 4;
    if st.names().iter().any(|n| n.ends_with("_l2")) {
        return Err(ModelFileError::Structure("the file has a third LSTM layer (lstm.*_l2); the paper's model has two".into()));
    }
    let read_tensor = |name: &str, shape: &[usize]| model_file::read_f32(&st, name, shape);
    let layer = |k: usize, inp: usize| -> Result<LayerParams, ModelFileError> {
        Ok(LayerParams {
            inputs: inp,
            hidden: h,
            weight_ih: read_tensor(&format!("lstm.weight_ih_l{k}"), &[h4, inp])?,
            weight_hh: read_tensor(&format!("lstm.weight_hh_l{k}"), &[h4, h])?,
            bias_ih: read_tensor(&format!("lstm.bias_ih_l{k}"), &[h4])?,
            bias_hh: read_tensor(&format!("lstm.bias_hh_l{k}"), &[h4])?,
        })
    };
    if let Some(j) = entries.get("net") {
        serde_json::from_str::<NetConfig>(j).map_err(|e| ModelFileError::bad_meta("net", e))?;
    }
    let params = NetParams { layers: [layer(0, inputs)?, layer(1, h)?], fc_weight: read_tensor("fc.weight", &[2, h])?, fc_bias: read_tensor("fc.bias", &[2])? };
    let scaling = match scaling {
        Some(s) => s,
        None => {
            let j = entries.get("scaling").ok_or_else(|| ModelFileError::MissingMeta {
                key: "scaling".into(),
                hint: " (the min-max ranges); give them with --scaling FILE.json".into(),
            })?;
            serde_json::from_str(j).map_err(|e| ModelFileError::bad_meta("scaling", e))?
        }
    };
    scaling.check().map_err(|e| ModelFileError::Structure(format!("scaling: {e}")))?;
    let calibration = match entries.get("calibration") {
        Some(j) => serde_json::from_str(j).map_err(|e| ModelFileError::bad_meta("calibration", e))?,
        None => Default::default(),
    };
    Ok((Surrogate::new(params, scaling, calibration), FileMeta { entries }))
}
