//! Named tensors and string metadata in one safetensors file: networks, optimiser state and
//! anything else a checkpoint needs (replay buffers, RNG states as `u64` tensors).
//! Ground layer (`nn`): imports only `rng`, `io` and the rest of `nn`.
//!
//! Files load in Python with `safetensors.torch.load_file` (or `safetensors.numpy.load_file`).
//! Writes are atomic: a temporary file in the same directory, synced, then renamed over the
//! target, so a crash mid-write leaves the previous checkpoint intact.

use std::collections::{BTreeMap, HashMap};
use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};

use safetensors::tensor::TensorView;
use safetensors::{Dtype, SafeTensorError, SafeTensors};

/// A value type a [`TensorStore`] can hold, stored little-endian as safetensors requires.
pub trait Element: Copy + 'static {
    const DTYPE: Dtype;
    fn extend_le(values: &[Self], out: &mut Vec<u8>);
    /// `bytes.len()` is a multiple of the element size (checked by the caller).
    fn decode_le(bytes: &[u8], out: &mut [Self]);
}

macro_rules! impl_element {
    ($t:ty, $dtype:expr) => {
        impl Element for $t {
            const DTYPE: Dtype = $dtype;
            fn extend_le(values: &[Self], out: &mut Vec<u8>) {
                out.reserve(values.len() * size_of::<$t>());
                for v in values {
                    out.extend_from_slice(&v.to_le_bytes());
                }
            }
            fn decode_le(bytes: &[u8], out: &mut [Self]) {
                for (o, chunk) in out.iter_mut().zip(bytes.chunks_exact(size_of::<$t>())) {
                    let mut raw = [0u8; size_of::<$t>()];
                    raw.copy_from_slice(chunk);
                    *o = <$t>::from_le_bytes(raw);
                }
            }
        }
    };
}

impl_element!(f32, Dtype::F32);
impl_element!(f64, Dtype::F64);
impl_element!(u64, Dtype::U64);

/// What can go wrong saving or reading a checkpoint; every variant names the file and/or the
/// tensor concerned.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    #[error("{}: {action}: {source}", path.display())]
    Io {
        path: PathBuf,
        action: &'static str,
        #[source]
        source: std::io::Error,
    },
    #[error("{}: not a valid safetensors file: {source}", path.display())]
    Format {
        path: PathBuf,
        #[source]
        source: SafeTensorError,
    },
    #[error("{}: cannot serialise: {source}", path.display())]
    Serialize {
        path: PathBuf,
        #[source]
        source: SafeTensorError,
    },
    #[error("{origin}tensor '{name}' is missing")]
    Missing { origin: String, name: String },
    #[error("{origin}tensor '{name}': expected shape {expected:?}, found {found:?}")]
    Shape {
        origin: String,
        name: String,
        expected: Vec<usize>,
        found: Vec<usize>,
    },
    #[error("{origin}tensor '{name}': expected dtype {expected:?}, found {found:?}")]
    Dtype {
        origin: String,
        name: String,
        expected: Dtype,
        found: Dtype,
    },
    #[error("{origin}metadata '{key}' is missing")]
    MissingMetadata { origin: String, key: String },
    #[error("{origin}metadata '{key}' = {value:?}: {reason}")]
    BadMetadata {
        origin: String,
        key: String,
        value: String,
        reason: String,
    },
}

#[derive(Clone, Debug, PartialEq)]
struct StoredTensor {
    dtype: Dtype,
    shape: Vec<usize>,
    /// Little-endian values, as in the file.
    bytes: Vec<u8>,
}

/// An in-memory set of named tensors plus a string-to-string metadata map, saved to and loaded
/// from one safetensors file.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TensorStore {
    tensors: BTreeMap<String, StoredTensor>,
    metadata: BTreeMap<String, String>,
    /// The file this store was loaded from, quoted in errors.
    origin: Option<PathBuf>,
}

impl TensorStore {
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds (or replaces) the tensor `name` of shape `shape` (row-major `values`).
    ///
    /// Panics if `values.len()` is not the product of `shape`: that is a bug in the caller,
    /// not a condition of the data.
    pub fn insert<E: Element>(&mut self, name: &str, shape: &[usize], values: &[E]) {
        let n: usize = shape.iter().product();
        assert_eq!(
            n,
            values.len(),
            "tensor '{name}': shape {shape:?} needs {n} values, got {}",
            values.len()
        );
        let mut bytes = Vec::new();
        E::extend_le(values, &mut bytes);
        self.tensors.insert(
            name.to_string(),
            StoredTensor {
                dtype: E::DTYPE,
                shape: shape.to_vec(),
                bytes,
            },
        );
    }

    /// Adds (or replaces) a metadata entry.
    pub fn set_metadata(&mut self, key: &str, value: &str) {
        self.metadata.insert(key.to_string(), value.to_string());
    }

    pub fn metadata(&self, key: &str) -> Option<&str> {
        self.metadata.get(key).map(String::as_str)
    }

    /// A metadata entry that must be present.
    pub fn require_metadata(&self, key: &str) -> Result<&str, StoreError> {
        self.metadata(key)
            .ok_or_else(|| StoreError::MissingMetadata {
                origin: self.origin_prefix(),
                key: key.to_string(),
            })
    }

    /// An error saying that metadata `key` cannot be understood, and why.
    pub fn bad_metadata(&self, key: &str, reason: &str) -> StoreError {
        StoreError::BadMetadata {
            origin: self.origin_prefix(),
            key: key.to_string(),
            value: self.metadata(key).unwrap_or_default().to_string(),
            reason: reason.to_string(),
        }
    }

    pub fn contains(&self, name: &str) -> bool {
        self.tensors.contains_key(name)
    }

    /// Tensor names, sorted.
    pub fn names(&self) -> impl Iterator<Item = &str> {
        self.tensors.keys().map(String::as_str)
    }

    /// The shape of tensor `name`, if present.
    pub fn shape(&self, name: &str) -> Option<&[usize]> {
        self.tensors.get(name).map(|t| t.shape.as_slice())
    }

    /// Tensor `name`, which must have dtype `E` and shape `expected_shape`.
    pub fn get<E: Element + Default>(
        &self,
        name: &str,
        expected_shape: &[usize],
    ) -> Result<Vec<E>, StoreError> {
        let n: usize = expected_shape.iter().product();
        let mut out = vec![E::default(); n];
        self.read_into(name, expected_shape, &mut out)?;
        Ok(out)
    }

    /// Like [`TensorStore::get`], writing into `out` (e.g. straight into a network's
    /// parameters).
    pub fn read_into<E: Element>(
        &self,
        name: &str,
        expected_shape: &[usize],
        out: &mut [E],
    ) -> Result<(), StoreError> {
        let t = self.tensors.get(name).ok_or_else(|| StoreError::Missing {
            origin: self.origin_prefix(),
            name: name.to_string(),
        })?;
        if t.dtype != E::DTYPE {
            return Err(StoreError::Dtype {
                origin: self.origin_prefix(),
                name: name.to_string(),
                expected: E::DTYPE,
                found: t.dtype,
            });
        }
        if t.shape != expected_shape {
            return Err(StoreError::Shape {
                origin: self.origin_prefix(),
                name: name.to_string(),
                expected: expected_shape.to_vec(),
                found: t.shape.clone(),
            });
        }
        let n: usize = expected_shape.iter().product();
        assert_eq!(
            out.len(),
            n,
            "read_into '{name}': output holds {} values, shape needs {n}",
            out.len()
        );
        E::decode_le(&t.bytes, out);
        Ok(())
    }

    /// Writes the store to `path` atomically (see the module docs).
    pub fn save(&self, path: impl AsRef<Path>) -> Result<(), StoreError> {
        let path = path.as_ref();
        let serialize_err = |source| StoreError::Serialize {
            path: path.to_path_buf(),
            source,
        };
        let views = self
            .tensors
            .iter()
            .map(|(name, t)| {
                Ok((
                    name.as_str(),
                    TensorView::new(t.dtype, t.shape.clone(), &t.bytes)?,
                ))
            })
            .collect::<Result<Vec<_>, SafeTensorError>>()
            .map_err(serialize_err)?;
        let metadata: HashMap<String, String> = self
            .metadata
            .iter()
            .map(|(k, v)| (k.clone(), v.clone()))
            .collect();
        let mut bytes = safetensors::serialize(views, Some(metadata)).map_err(serialize_err)?;
        canonical_header(&mut bytes);
        write_atomic(path, &bytes)
    }

    /// Reads a file written by [`TensorStore::save`] (or by Python's `safetensors`).
    pub fn load(path: impl AsRef<Path>) -> Result<Self, StoreError> {
        let path = path.as_ref();
        let bytes = fs::read(path).map_err(|source| StoreError::Io {
            path: path.to_path_buf(),
            action: "reading",
            source,
        })?;
        let format_err = |source| StoreError::Format {
            path: path.to_path_buf(),
            source,
        };
        let (_, header) = SafeTensors::read_metadata(&bytes).map_err(format_err)?;
        let file = SafeTensors::deserialize(&bytes).map_err(format_err)?;
        let tensors = file
            .iter()
            .map(|(name, view)| {
                let t = StoredTensor {
                    dtype: view.dtype(),
                    shape: view.shape().to_vec(),
                    bytes: view.data().to_vec(),
                };
                (name.to_string(), t)
            })
            .collect();
        let metadata = header
            .metadata()
            .as_ref()
            .map(|m| m.iter().map(|(k, v)| (k.clone(), v.clone())).collect())
            .unwrap_or_default();
        Ok(Self {
            tensors,
            metadata,
            origin: Some(path.to_path_buf()),
        })
    }

    fn origin_prefix(&self) -> String {
        match &self.origin {
            Some(p) => format!("{}: ", p.display()),
            None => String::new(),
        }
    }
}

/// Rewrites the JSON header of a serialised safetensors buffer with its keys sorted.
///
/// `safetensors::serialize` takes the metadata as a `HashMap`, whose iteration order is
/// random per process: the same store would give different bytes in two runs. The header is
/// the same set of entries in another order, so its compact JSON has the same length and the
/// data offsets are unchanged; only the order of the text changes.
fn canonical_header(bytes: &mut [u8]) {
    let Some(len) = bytes.get(..8).and_then(|b| <[u8; 8]>::try_from(b).ok()) else {
        return;
    };
    let n = u64::from_le_bytes(len) as usize;
    let Some(header) = bytes.get(8..8 + n) else {
        return;
    };
    // serde_json's default map is a BTreeMap: parsing and printing sorts every object.
    let Ok(value) = serde_json::from_slice::<serde_json::Value>(header) else {
        return;
    };
    let text = value.to_string();
    if text.len() <= n {
        let out = &mut bytes[8..8 + n];
        out[..text.len()].copy_from_slice(text.as_bytes());
        out[text.len()..].fill(b' ');
    }
}

/// Writes `bytes` to `path` atomically: to a temporary file in the same directory (so the
/// rename cannot cross file systems), flushed to disk, then renamed over `path`.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), StoreError> {
    let io_err = |action, source| StoreError::Io {
        path: path.to_path_buf(),
        action,
        source,
    };
    let file_name = path
        .file_name()
        .ok_or_else(|| io_err("saving", std::io::Error::other("the path names no file")))?;
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let tmp = dir.join(format!(
        ".{}.tmp-{}",
        file_name.to_string_lossy(),
        std::process::id()
    ));
    let result = (|| {
        let mut f = fs::File::create(&tmp).map_err(|e| io_err("creating a temporary file", e))?;
        f.write_all(bytes).map_err(|e| io_err("writing", e))?;
        f.sync_all().map_err(|e| io_err("syncing", e))?;
        fs::rename(&tmp, path).map_err(|e| io_err("renaming the temporary file", e))
    })();
    if result.is_err() {
        // Best effort: do not leave a half-written temporary file behind.
        let _ = fs::remove_file(&tmp);
    }
    result
}
