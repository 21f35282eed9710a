//! A deterministic safetensors writer: the same tensors and metadata give the same bytes.
//!
//! The `safetensors` crate serialises `__metadata__` from a `HashMap`, whose order changes
//! from run to run; datasets and models must be byte-identical for a seed, so files are
//! written here (metadata keys sorted, tensors in the given order, header padded to 8 bytes
//! with spaces as the format allows) and read back with the `safetensors` crate.

use std::collections::BTreeMap;

/// Element type of a tensor being written.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dtype {
    F32,
    U32,
    U8,
    I64,
    BF16,
    I8,
}

impl Dtype {
    fn name(self) -> &'static str {
        match self {
            Dtype::F32 => "F32",
            Dtype::U32 => "U32",
            Dtype::U8 => "U8",
            Dtype::I64 => "I64",
            Dtype::BF16 => "BF16",
            Dtype::I8 => "I8",
        }
    }
    pub fn size(self) -> usize {
        match self {
            Dtype::F32 | Dtype::U32 => 4,
            Dtype::U8 | Dtype::I8 => 1,
            Dtype::I64 => 8,
            Dtype::BF16 => 2,
        }
    }
}

/// One tensor to write: name, type, shape and little-endian bytes.
pub struct TensorOut<'a> {
    pub name: String,
    pub dtype: Dtype,
    pub shape: Vec<usize>,
    pub data: std::borrow::Cow<'a, [u8]>,
}

impl<'a> TensorOut<'a> {
    pub fn f32(name: impl Into<String>, shape: Vec<usize>, values: &[f32]) -> TensorOut<'a> {
        TensorOut {
            name: name.into(),
            dtype: Dtype::F32,
            shape,
            data: values
                .iter()
                .flat_map(|v| v.to_le_bytes())
                .collect::<Vec<u8>>()
                .into(),
        }
    }
    pub fn u32(name: impl Into<String>, shape: Vec<usize>, values: &[u32]) -> TensorOut<'a> {
        TensorOut {
            name: name.into(),
            dtype: Dtype::U32,
            shape,
            data: values
                .iter()
                .flat_map(|v| v.to_le_bytes())
                .collect::<Vec<u8>>()
                .into(),
        }
    }
    pub fn u8(name: impl Into<String>, shape: Vec<usize>, values: &'a [u8]) -> TensorOut<'a> {
        TensorOut {
            name: name.into(),
            dtype: Dtype::U8,
            shape,
            data: values.into(),
        }
    }
}

/// The bytes of a safetensors file holding `tensors` and `metadata`.
pub fn serialize(tensors: &[TensorOut<'_>], metadata: &BTreeMap<String, String>) -> Vec<u8> {
    // The header is built as text so the order is ours: metadata (keys sorted, as a BTreeMap
    // serialises), then the tensors in the given order.
    let mut text = String::from("{");
    if !metadata.is_empty() {
        text.push_str("\"__metadata__\":");
        text.push_str(&json(metadata));
    }
    let mut offset = 0usize;
    for t in tensors {
        if text.len() > 1 {
            text.push(',');
        }
        let end = offset + t.data.len();
        text.push_str(&json(&t.name));
        text.push(':');
        text.push_str(&json(&serde_json::json!({
            "dtype": t.dtype.name(),
            "shape": t.shape,
            "data_offsets": [offset, end],
        })));
        offset = end;
    }
    text.push('}');
    while text.len() % 8 != 0 {
        text.push(' ');
    }
    let mut out = Vec::with_capacity(8 + text.len() + offset);
    out.extend_from_slice(&(text.len() as u64).to_le_bytes());
    out.extend_from_slice(text.as_bytes());
    for t in tensors {
        out.extend_from_slice(&t.data);
    }
    out
}

/// Serialising strings, maps of strings and `json!` values cannot fail.
fn json<T: serde::Serialize + ?Sized>(v: &T) -> String {
    serde_json::to_string(v).unwrap_or_default()
}

/// Parses safetensors bytes and their `__metadata__` (a file without one is refused): the
/// first step of reading a dataset or a model file. The error is the reason, in words.
pub fn parse(
    bytes: &[u8],
) -> std::result::Result<
    (
        safetensors::SafeTensors<'_>,
        std::collections::HashMap<String, String>,
    ),
    String,
> {
    let st = safetensors::SafeTensors::deserialize(bytes)
        .map_err(|e| format!("invalid safetensors: {e}"))?;
    let (_, header) = safetensors::SafeTensors::read_metadata(bytes)
        .map_err(|e| format!("invalid safetensors: {e}"))?;
    let meta = header
        .metadata()
        .clone()
        .ok_or_else(|| "no __metadata__".to_string())?;
    Ok((st, meta))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_crate_reads_what_we_write_and_the_bytes_are_stable() {
        let mut meta = BTreeMap::new();
        for i in 0..20 {
            meta.insert(format!("key{i}"), format!("value {i}"));
        }
        let a = [1.0f32, 2.5, -3.0];
        let b = [7u32, 8];
        let tensors = [
            TensorOut::f32("a", vec![3], &a),
            TensorOut::u32("b", vec![1, 2], &b),
            TensorOut::u8("c", vec![0], &[]),
        ];
        let bytes = serialize(&tensors, &meta);
        assert_eq!(bytes, serialize(&tensors, &meta));
        let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
        let ta = st.tensor("a").unwrap();
        assert_eq!(ta.shape(), &[3]);
        assert_eq!(ta.dtype(), safetensors::Dtype::F32);
        assert_eq!(ta.data(), &tensors[0].data[..]);
        assert_eq!(st.tensor("b").unwrap().shape(), &[1, 2]);
        let (_, m) = safetensors::SafeTensors::read_metadata(&bytes).unwrap();
        let m = m.metadata().clone().unwrap();
        assert_eq!(m.len(), 20);
        assert_eq!(m["key7"], "value 7");
    }
}
