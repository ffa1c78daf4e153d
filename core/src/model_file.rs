//! What the readers of model files (the surrogate's, `surrogate::weights`, and the policies',
//! `agents::policy`) share: safetensors of little-endian f32 tensors with JSON metadata, and
//! the typed error that names the tensor or metadata key at fault.

use std::collections::HashMap;

use safetensors::tensor::{Dtype, SafeTensors};

/// Why a model file cannot be read; each names what is at fault.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ModelFileError {
    /// The bytes are not a safetensors file.
    #[error("not a safetensors file: {0}")]
    NotSafetensors(String),
    /// A tensor the model needs is absent.
    #[error("missing tensor '{0}'")]
    MissingTensor(String),
    /// A tensor of another type than f32.
    #[error("tensor '{name}' is {dtype}, expected F32")]
    NotF32 {
        /// The tensor.
        name: String,
        /// Its type.
        dtype: String,
    },
    /// A tensor of another shape than the model's.
    #[error("tensor '{name}' has shape {found:?}, expected {expected:?}")]
    Shape {
        /// The tensor.
        name: String,
        /// Its shape.
        found: Vec<usize>,
        /// The shape the model needs.
        expected: Vec<usize>,
    },
    /// A tensor with a NaN or an infinity.
    #[error("tensor '{name}' has a non-finite value at flat index {index}")]
    NonFinite {
        /// The tensor.
        name: String,
        /// Where, in the flattened tensor.
        index: usize,
    },
    /// A metadata entry the file must have is absent.
    #[error("metadata has no '{key}'{hint}")]
    MissingMeta {
        /// The key.
        key: String,
        /// What it means (e.g. " (not a policy file?)"), or "".
        hint: String,
    },
    /// A metadata entry that does not read.
    #[error("metadata '{key}': {problem}")]
    BadMeta {
        /// The key.
        key: String,
        /// What is wrong with it.
        problem: String,
    },
    /// The tensors do not make the model the file says it is.
    #[error("{0}")]
    Structure(String),
}

impl ModelFileError {
    /// A metadata entry `key` that does not read, and why.
    pub fn bad_meta(key: &str, problem: impl ToString) -> ModelFileError {
        ModelFileError::BadMeta { key: key.to_string(), problem: problem.to_string() }
    }
}

/// The tensors and the metadata of a safetensors file.
pub fn open(bytes: &[u8]) -> Result<(SafeTensors<'_>, HashMap<String, String>), ModelFileError> {
    let (_, header) = SafeTensors::read_metadata(bytes).map_err(|e| ModelFileError::NotSafetensors(e.to_string()))?;
    let meta = header.metadata().clone().unwrap_or_default();
    let st = SafeTensors::deserialize(bytes).map_err(|e| ModelFileError::NotSafetensors(e.to_string()))?;
    Ok((st, meta))
}

/// The f32 tensor `name` of shape `shape`, checked to be finite.
pub fn read_f32(st: &SafeTensors<'_>, name: &str, shape: &[usize]) -> Result<Vec<f32>, ModelFileError> {
    let v = st.tensor(name).map_err(|_| ModelFileError::MissingTensor(name.to_string()))?;
    if v.dtype() != Dtype::F32 {
        return Err(ModelFileError::NotF32 { name: name.to_string(), dtype: format!("{:?}", v.dtype()) });
    }
    if v.shape() != shape {
        return Err(ModelFileError::Shape { name: name.to_string(), found: v.shape().to_vec(), expected: shape.to_vec() });
    }
    let data: Vec<f32> = v.data().chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect();
    if let Some(index) = data.iter().position(|x| !x.is_finite()) {
        return Err(ModelFileError::NonFinite { name: name.to_string(), index });
    }
    Ok(data)
}
