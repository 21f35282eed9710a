//! Typed parameter ids: which tensor of which layer, named as model files (and candle's
//! `VarBuilder`) name it.

use std::fmt;
use std::str::FromStr;

use super::Level;
use crate::ModelError;

/// Which tensor of an affine layer.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ParamKind {
    Weight,
    Bias,
}

impl ParamKind {
    pub fn as_str(self) -> &'static str {
        match self {
            ParamKind::Weight => "weight",
            ParamKind::Bias => "bias",
        }
    }

    fn parse(s: &str) -> Option<ParamKind> {
        match s {
            "weight" => Some(ParamKind::Weight),
            "bias" => Some(ParamKind::Bias),
            _ => None,
        }
    }
}

/// One parameter tensor of a [`Plan`](super::Plan). `Display` gives its checkpoint key
/// (`input.shift`, `conv1.patch.index.tip.weight`, `fc1.bias`, `out.weight`), and
/// [`ParamId::parse`] / [`FromStr`] read one back.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub enum ParamId {
    /// `input.shift`: the per-value shift of the input standardisation.
    InputShift,
    /// `input.scale`: the per-value scale of the input standardisation.
    InputScale,
    /// `conv{layer}.{level}.{region}.{kind}`: the filters of one region.
    Conv {
        /// 1, 2 or 3 (as [`ConvPlan::index`](super::ConvPlan::index)).
        layer: usize,
        level: Level,
        /// The region's name (a patch such as `index.tip`, a finger, or `hand`).
        region: String,
        kind: ParamKind,
    },
    /// `fc1.{kind}`: the first fully connected layer.
    Fc1(ParamKind),
    /// `out.{kind}`: the output layer.
    Out(ParamKind),
}

impl ParamId {
    /// Whether the parameter belongs to the feature extractor: the convolution layers and
    /// the input standardisation (what transfer learning copies and freezes).
    pub fn is_feature(&self) -> bool {
        !matches!(self, ParamId::Fc1(_) | ParamId::Out(_))
    }

    /// Whether training updates it (all but the input standardisation).
    pub fn is_trainable(&self) -> bool {
        !matches!(self, ParamId::InputShift | ParamId::InputScale)
    }

    /// A convolution region's weight, which the packed paths keep as an im2col matrix.
    pub fn is_conv_weight(&self) -> bool {
        matches!(
            self,
            ParamId::Conv {
                kind: ParamKind::Weight,
                ..
            }
        )
    }

    /// Weight or bias; `None` for the standardisation.
    pub fn kind(&self) -> Option<ParamKind> {
        match self {
            ParamId::Conv { kind, .. } | ParamId::Fc1(kind) | ParamId::Out(kind) => Some(*kind),
            ParamId::InputShift | ParamId::InputScale => None,
        }
    }

    /// The id of checkpoint key `key`, `None` if no plan has such a parameter.
    pub fn parse(key: &str) -> Option<ParamId> {
        match key {
            "input.shift" => return Some(ParamId::InputShift),
            "input.scale" => return Some(ParamId::InputScale),
            _ => {}
        }
        let (layer, kind) = key.rsplit_once('.')?;
        let kind = ParamKind::parse(kind)?;
        match layer {
            "fc1" => return Some(ParamId::Fc1(kind)),
            "out" => return Some(ParamId::Out(kind)),
            _ => {}
        }
        let (conv, rest) = layer.split_once('.')?;
        let index: usize = conv.strip_prefix("conv")?.parse().ok()?;
        let (level, region) = rest.split_once('.')?;
        let level = [Level::Patch, Level::Finger, Level::Hand]
            .into_iter()
            .find(|l| l.as_str() == level)?;
        (!region.is_empty() && (1..=3).contains(&index)).then(|| ParamId::Conv {
            layer: index,
            level,
            region: region.to_string(),
            kind,
        })
    }
}

impl fmt::Display for ParamId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ParamId::InputShift => f.write_str("input.shift"),
            ParamId::InputScale => f.write_str("input.scale"),
            ParamId::Conv {
                layer,
                level,
                region,
                kind,
            } => write!(
                f,
                "conv{layer}.{}.{region}.{}",
                level.as_str(),
                kind.as_str()
            ),
            ParamId::Fc1(kind) => write!(f, "fc1.{}", kind.as_str()),
            ParamId::Out(kind) => write!(f, "out.{}", kind.as_str()),
        }
    }
}

impl FromStr for ParamId {
    type Err = ModelError;

    fn from_str(key: &str) -> Result<ParamId, ModelError> {
        ParamId::parse(key).ok_or_else(|| ModelError::UnknownParam {
            key: key.to_string(),
        })
    }
}

/// A parameter and its shape, in the order files hold them.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ParamSpec {
    pub id: ParamId,
    /// The checkpoint key, `id.to_string()` (kept: every tensor-map lookup needs it).
    pub name: String,
    pub shape: Vec<usize>,
}

impl ParamSpec {
    pub fn new(id: ParamId, shape: Vec<usize>) -> ParamSpec {
        ParamSpec {
            name: id.to_string(),
            id,
            shape,
        }
    }

    /// Values of the tensor.
    pub fn len(&self) -> usize {
        self.shape.iter().product()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_round_trip_and_unknown_keys_are_refused() {
        let ids = [
            ParamId::InputShift,
            ParamId::InputScale,
            ParamId::Conv {
                layer: 1,
                level: Level::Patch,
                region: "index.tip".into(),
                kind: ParamKind::Weight,
            },
            ParamId::Conv {
                layer: 3,
                level: Level::Hand,
                region: "hand".into(),
                kind: ParamKind::Bias,
            },
            ParamId::Fc1(ParamKind::Weight),
            ParamId::Out(ParamKind::Bias),
        ];
        let keys = [
            "input.shift",
            "input.scale",
            "conv1.patch.index.tip.weight",
            "conv3.hand.hand.bias",
            "fc1.weight",
            "out.bias",
        ];
        for (id, key) in ids.iter().zip(keys) {
            assert_eq!(id.to_string(), key);
            assert_eq!(&key.parse::<ParamId>().unwrap(), id);
        }
        for bad in [
            "",
            "input",
            "input.mean",
            "fc2.weight",
            "fc1.gain",
            "conv4.patch.thumb.weight",
            "conv1.palm.thumb.weight",
            "conv1.patch..weight",
            "conv1.patch.weight",
        ] {
            assert!(ParamId::parse(bad).is_none(), "{bad:?}");
            assert!(bad.parse::<ParamId>().is_err(), "{bad:?}");
        }
    }

    #[test]
    fn feature_and_trainable_sets() {
        let conv = ParamId::parse("conv2.finger.thumb.bias").unwrap();
        assert!(conv.is_feature() && conv.is_trainable() && !conv.is_conv_weight());
        assert!(ParamId::InputScale.is_feature() && !ParamId::InputScale.is_trainable());
        let fc1 = ParamId::Fc1(ParamKind::Weight);
        assert!(!fc1.is_feature() && fc1.is_trainable() && !fc1.is_conv_weight());
        assert!(ParamId::parse("conv1.hand.hand.weight")
            .unwrap()
            .is_conv_weight());
    }
}
