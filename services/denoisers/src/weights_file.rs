//! Weight files: safetensors of little-endian `f32` tensors, read and
//! written with the `safetensors` crate alone, so that loading a model links
//! no training engine. Training writes its networks through
//! [`write`] too, so a file's bytes depend on the weights alone: the header
//! lists the tensors by name and holds one metadata entry, `method`.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use safetensors::{Dtype, SafeTensorError, SafeTensors};

/// One tensor of a weight file: its shape and its values, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct Tensor {
    /// Its shape.
    pub shape: Vec<usize>,
    /// Its values, row-major.
    pub values: Vec<f32>,
}

/// A weight file that could not be written or read, or does not fit the
/// network its `config.json` describes.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum WeightsError {
    /// The file could not be read.
    #[error(transparent)]
    Read(#[from] formats::IoError),
    /// The file could not be written.
    #[error("cannot write the weight file")]
    Write(#[from] formats::staged::AtomicWriteError),
    /// The bytes are not a safetensors file, or the tensors cannot be serialised.
    #[error("{path}: safetensors error")]
    Safetensors {
        /// The file.
        path: PathBuf,
        /// The safetensors crate's error.
        #[source]
        source: SafeTensorError,
    },
    /// A tensor is not of 32-bit floats.
    #[error("{path}: tensor `{tensor}` holds {dtype:?}, not F32")]
    Dtype {
        /// The file.
        path: PathBuf,
        /// The tensor.
        tensor: String,
        /// What it holds.
        dtype: Dtype,
    },
    /// The weight file lacks a tensor that `config.json` implies.
    #[error("{path}: no tensor `{tensor}`, which config.json implies")]
    MissingTensor {
        /// The file.
        path: PathBuf,
        /// The tensor.
        tensor: String,
    },
    /// The weight file has a tensor that `config.json` does not imply.
    #[error("{path}: tensor `{tensor}` is not part of the model config.json describes")]
    UnexpectedTensor {
        /// The file.
        path: PathBuf,
        /// The tensor.
        tensor: String,
    },
    /// A tensor's shape disagrees with `config.json`.
    #[error("{path}: tensor `{tensor}` has shape {found:?}, config.json implies {expected:?}")]
    TensorShape {
        /// The file.
        path: PathBuf,
        /// The tensor.
        tensor: String,
        /// Shape the config implies.
        expected: Vec<usize>,
        /// Shape in the file.
        found: Vec<usize>,
    },
}

/// A tensor as the serialiser sees it.
struct View {
    shape: Vec<usize>,
    bytes: Vec<u8>,
}

impl safetensors::View for View {
    fn dtype(&self) -> Dtype {
        Dtype::F32
    }
    fn shape(&self) -> &[usize] {
        &self.shape
    }
    fn data(&self) -> std::borrow::Cow<'_, [u8]> {
        (&self.bytes[..]).into()
    }
    fn data_len(&self) -> usize {
        self.bytes.len()
    }
}

/// Write `tensors` (name, shape, values) to `path`, durably and in place of
/// any earlier file ([`formats::staged::write_atomically`]), with the single
/// metadata entry `method`.
pub fn write(path: &Path, method: &str, tensors: &[(String, Tensor)]) -> Result<(), WeightsError> {
    let views = tensors.iter().map(|(name, t)| {
        (name, View { shape: t.shape.clone(), bytes: t.values.iter().flat_map(|v| v.to_le_bytes()).collect() })
    });
    let metadata = HashMap::from([("method".to_owned(), method.to_owned())]);
    let bytes = safetensors::serialize(views, Some(metadata))
        .map_err(|source| WeightsError::Safetensors { path: path.into(), source })?;
    Ok(formats::staged::write_atomically(path, &bytes)?)
}

/// A weight file read whole, taken apart tensor by tensor against the shapes
/// a config implies: [`Self::take`] each, then [`Self::finish`] refuses any
/// tensor left over.
#[derive(Debug)]
pub struct WeightFile {
    path: PathBuf,
    tensors: BTreeMap<String, Tensor>,
}

impl WeightFile {
    /// Read and parse `path`; every tensor must hold `f32`.
    pub fn read(path: &Path) -> Result<Self, WeightsError> {
        let bytes = std::fs::read(path).map_err(formats::IoError::at("reading", path))?;
        let parsed = SafeTensors::deserialize(&bytes)
            .map_err(|source| WeightsError::Safetensors { path: path.into(), source })?;
        let mut tensors = BTreeMap::new();
        for (name, view) in parsed.tensors() {
            if view.dtype() != Dtype::F32 {
                return Err(WeightsError::Dtype { path: path.into(), tensor: name, dtype: view.dtype() });
            }
            let values = view.data().chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect();
            tensors.insert(name, Tensor { shape: view.shape().to_vec(), values });
        }
        Ok(Self { path: path.into(), tensors })
    }

    /// The values of tensor `name`, which must have `shape`.
    pub fn take(&mut self, name: &str, shape: &[usize]) -> Result<Vec<f32>, WeightsError> {
        let path = || self.path.clone();
        let tensor = self
            .tensors
            .remove(name)
            .ok_or_else(|| WeightsError::MissingTensor { path: path(), tensor: name.into() })?;
        if tensor.shape != shape {
            return Err(WeightsError::TensorShape {
                path: path(),
                tensor: name.into(),
                expected: shape.to_vec(),
                found: tensor.shape,
            });
        }
        Ok(tensor.values)
    }

    /// Done taking: a tensor not taken is not part of the model.
    pub fn finish(self) -> Result<(), WeightsError> {
        match self.tensors.into_keys().next() {
            Some(tensor) => Err(WeightsError::UnexpectedTensor { path: self.path, tensor }),
            None => Ok(()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("conemap-weights-{}-{name}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        dir.join("w.safetensors")
    }

    #[test]
    fn tensors_come_back_as_written_and_the_bytes_depend_on_the_weights_alone() {
        let path = scratch("trip");
        let a = Tensor { shape: vec![2, 3], values: vec![1.0, -2.5, 3.0, f32::MIN_POSITIVE, 0.0, 7.0] };
        let b = Tensor { shape: vec![3], values: vec![0.5, 0.25, -0.125] };
        write(&path, "test", &[("b".to_owned(), b.clone()), ("a".to_owned(), a.clone())]).unwrap();
        let first = std::fs::read(&path).unwrap();
        write(&path, "test", &[("a".to_owned(), a.clone()), ("b".to_owned(), b)]).unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), first, "the order given does not change the bytes");
        let mut file = WeightFile::read(&path).unwrap();
        assert_eq!(file.take("a", &[2, 3]).unwrap(), a.values);
        assert!(matches!(file.take("b", &[4]), Err(WeightsError::TensorShape { found, .. }) if found == [3]));
        let mut file = WeightFile::read(&path).unwrap();
        assert!(matches!(file.take("c", &[1]), Err(WeightsError::MissingTensor { tensor, .. }) if tensor == "c"));
        file.take("a", &[2, 3]).unwrap();
        assert!(matches!(file.finish(), Err(WeightsError::UnexpectedTensor { tensor, .. }) if tensor == "b"));
        std::fs::write(&path, b"not a weight file").unwrap();
        assert!(matches!(WeightFile::read(&path), Err(WeightsError::Safetensors { .. })));
        std::fs::remove_dir_all(path.parent().unwrap()).unwrap();
    }
}
