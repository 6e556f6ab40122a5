//! `ssac export --format onnx`: the deterministic policy (and SSAC's gate) as an ONNX model.
//!
//! The protobuf encoding is `prost`'s; the message structs below are the subset of the
//! official `onnx.proto` (IR version 7, opset 13) this exporter writes, with the field numbers
//! of that file. (The `onnx-protobuf` crate carries the whole schema through the `protobuf`
//! crate's generated code; these nine messages are all we need, and `prost` is also what
//! the TensorBoard writer uses.)
//!
//! Graph: input `obs` `[batch, obs_dim]` float32; outputs `action` (in [-1, 1]) and `torque`
//! (N m) `[batch, 1]`; SSAC adds `gate` = G(s) `[batch, 1]`. The model's metadata carries what
//! the switched controller needs besides the networks (hysteresis thresholds, LQR gain, goal,
//! substep length).

use prost::Message;

use super::model::{Dense, Head, Model, NORM_CLIP, NORM_EPS};
use crate::nn::Activation;

pub const IR_VERSION: i64 = 7;
pub const OPSET: i64 = 13;
const FLOAT: i32 = 1;
const INT64: i32 = 7;

#[derive(Clone, PartialEq, Message)]
pub struct ModelProto {
    #[prost(int64, tag = "1")]
    pub ir_version: i64,
    #[prost(message, repeated, tag = "8")]
    pub opset_import: Vec<OperatorSetIdProto>,
    #[prost(string, tag = "2")]
    pub producer_name: String,
    #[prost(string, tag = "3")]
    pub producer_version: String,
    #[prost(string, tag = "6")]
    pub doc_string: String,
    #[prost(message, optional, tag = "7")]
    pub graph: Option<GraphProto>,
    #[prost(message, repeated, tag = "14")]
    pub metadata_props: Vec<StringStringEntryProto>,
}

#[derive(Clone, PartialEq, Message)]
pub struct OperatorSetIdProto {
    #[prost(string, tag = "1")]
    pub domain: String,
    #[prost(int64, tag = "2")]
    pub version: i64,
}

#[derive(Clone, PartialEq, Message)]
pub struct StringStringEntryProto {
    #[prost(string, tag = "1")]
    pub key: String,
    #[prost(string, tag = "2")]
    pub value: String,
}

#[derive(Clone, PartialEq, Message)]
pub struct GraphProto {
    #[prost(message, repeated, tag = "1")]
    pub node: Vec<NodeProto>,
    #[prost(string, tag = "2")]
    pub name: String,
    #[prost(message, repeated, tag = "5")]
    pub initializer: Vec<TensorProto>,
    #[prost(message, repeated, tag = "11")]
    pub input: Vec<ValueInfoProto>,
    #[prost(message, repeated, tag = "12")]
    pub output: Vec<ValueInfoProto>,
}

#[derive(Clone, PartialEq, Message)]
pub struct NodeProto {
    #[prost(string, repeated, tag = "1")]
    pub input: Vec<String>,
    #[prost(string, repeated, tag = "2")]
    pub output: Vec<String>,
    #[prost(string, tag = "3")]
    pub name: String,
    #[prost(string, tag = "4")]
    pub op_type: String,
    #[prost(message, repeated, tag = "5")]
    pub attribute: Vec<AttributeProto>,
}

#[derive(Clone, PartialEq, Message)]
pub struct AttributeProto {
    #[prost(string, tag = "1")]
    pub name: String,
    /// AttributeType: INT = 2.
    #[prost(int32, tag = "20")]
    pub r#type: i32,
    #[prost(int64, tag = "3")]
    pub i: i64,
}

#[derive(Clone, PartialEq, Message)]
pub struct TensorProto {
    #[prost(int64, repeated, tag = "1")]
    pub dims: Vec<i64>,
    /// FLOAT = 1, INT64 = 7.
    #[prost(int32, tag = "2")]
    pub data_type: i32,
    #[prost(float, repeated, tag = "4")]
    pub float_data: Vec<f32>,
    #[prost(int64, repeated, tag = "7")]
    pub int64_data: Vec<i64>,
    #[prost(string, tag = "8")]
    pub name: String,
}

#[derive(Clone, PartialEq, Message)]
pub struct ValueInfoProto {
    #[prost(string, tag = "1")]
    pub name: String,
    #[prost(message, optional, tag = "2")]
    pub r#type: Option<TypeProto>,
}

#[derive(Clone, PartialEq, Message)]
pub struct TypeProto {
    #[prost(message, optional, tag = "1")]
    pub tensor_type: Option<TensorTypeProto>,
}

/// `TypeProto.Tensor`.
#[derive(Clone, PartialEq, Message)]
pub struct TensorTypeProto {
    #[prost(int32, tag = "1")]
    pub elem_type: i32,
    #[prost(message, optional, tag = "2")]
    pub shape: Option<TensorShapeProto>,
}

#[derive(Clone, PartialEq, Message)]
pub struct TensorShapeProto {
    #[prost(message, repeated, tag = "1")]
    pub dim: Vec<Dimension>,
}

/// `TensorShapeProto.Dimension`: a fixed size or a named (free) one.
#[derive(Clone, PartialEq, Message)]
pub struct Dimension {
    #[prost(int64, optional, tag = "1")]
    pub dim_value: Option<i64>,
    #[prost(string, optional, tag = "2")]
    pub dim_param: Option<String>,
}

/// Builds the graph node by node.
#[derive(Default)]
struct Graph {
    nodes: Vec<NodeProto>,
    init: Vec<TensorProto>,
}

impl Graph {
    fn constant(&mut self, name: &str, dims: &[usize], values: Vec<f32>) -> String {
        self.init.push(TensorProto {
            dims: dims.iter().map(|&d| d as i64).collect(),
            data_type: FLOAT,
            float_data: values,
            name: name.to_string(),
            ..TensorProto::default()
        });
        name.to_string()
    }

    fn ints(&mut self, name: &str, values: Vec<i64>) -> String {
        self.init.push(TensorProto {
            dims: vec![values.len() as i64],
            data_type: INT64,
            int64_data: values,
            name: name.to_string(),
            ..TensorProto::default()
        });
        name.to_string()
    }

    fn node(&mut self, op: &str, inputs: &[&str], output: &str, attrs: &[(&str, i64)]) -> String {
        self.nodes.push(NodeProto {
            input: inputs.iter().map(|s| s.to_string()).collect(),
            output: vec![output.to_string()],
            name: format!("{output}_{op}"),
            op_type: op.to_string(),
            attribute: attrs
                .iter()
                .map(|&(name, i)| AttributeProto {
                    name: name.to_string(),
                    r#type: 2,
                    i,
                })
                .collect(),
        });
        output.to_string()
    }

    /// `Gemm(x, W, b, transB = 1)` and the activation, layer by layer.
    fn dense(&mut self, prefix: &str, net: &Dense, mut x: String) -> String {
        let last = net.layers.len() - 1;
        for (l, (w, b)) in net.layers.iter().enumerate() {
            let (n_in, n_out) = (net.sizes[l], net.sizes[l + 1]);
            let wn = self.constant(
                &format!("{prefix}.{}.weight", 2 * l),
                &[n_out, n_in],
                w.clone(),
            );
            let bn = self.constant(&format!("{prefix}.{}.bias", 2 * l), &[n_out], b.clone());
            let z = self.node(
                "Gemm",
                &[&x, &wn, &bn],
                &format!("{prefix}_z{l}"),
                &[("transB", 1)],
            );
            x = if l == last {
                z
            } else {
                let op = match net.activation {
                    Activation::Relu => "Relu",
                    Activation::Tanh => "Tanh",
                };
                self.node(op, &[&z], &format!("{prefix}_h{l}"), &[])
            };
        }
        x
    }
}

fn tensor_info(name: &str, elem_type: i32, dims: &[Dimension]) -> ValueInfoProto {
    ValueInfoProto {
        name: name.to_string(),
        r#type: Some(TypeProto {
            tensor_type: Some(TensorTypeProto {
                elem_type,
                shape: Some(TensorShapeProto { dim: dims.to_vec() }),
            }),
        }),
    }
}

fn batch_by(n: usize) -> [Dimension; 2] {
    [
        Dimension {
            dim_value: None,
            dim_param: Some("batch".into()),
        },
        Dimension {
            dim_value: Some(n as i64),
            dim_param: None,
        },
    ]
}

/// The ONNX model of `model`, encoded.
pub fn encode(model: &Model, source: &str) -> Vec<u8> {
    build(model, source).encode_to_vec()
}

/// The ONNX model of `model`.
pub fn build(model: &Model, source: &str) -> ModelProto {
    let mut g = Graph::default();
    let o = model.obs_dim();
    let mut x = "obs".to_string();
    if let Some((mean, var)) = &model.obs_norm {
        let m = g.constant("obs_mean", &[o], mean.iter().map(|&v| v as f32).collect());
        let s = g.constant(
            "obs_std",
            &[o],
            var.iter().map(|&v| (v + NORM_EPS).sqrt() as f32).collect(),
        );
        let lo = g.constant("norm_min", &[], vec![-NORM_CLIP as f32]);
        let hi = g.constant("norm_max", &[], vec![NORM_CLIP as f32]);
        let centred = g.node("Sub", &[&x, &m], "obs_centred", &[]);
        let scaled = g.node("Div", &[&centred, &s], "obs_scaled", &[]);
        x = g.node("Clip", &[&scaled, &lo, &hi], "obs_normalised", &[]);
    }
    let y = g.dense("policy", &model.policy, x);
    let action = match model.head {
        Head::TanhOfMean => {
            let starts = g.ints("mu_starts", vec![0]);
            let ends = g.ints("mu_ends", vec![1]);
            let axes = g.ints("mu_axes", vec![1]);
            let mu = g.node("Slice", &[&y, &starts, &ends, &axes], "mu", &[]);
            g.node("Tanh", &[&mu], "action", &[])
        }
        Head::Tanh => g.node("Tanh", &[&y], "action", &[]),
        Head::Clip => {
            let lo = g.constant("action_min", &[], vec![-1.0]);
            let hi = g.constant("action_max", &[], vec![1.0]);
            g.node("Clip", &[&y, &lo, &hi], "action", &[])
        }
    };
    let limit = g.constant("max_torque", &[], vec![model.max_torque as f32]);
    g.node("Mul", &[&action, &limit], "torque", &[]);
    let mut outputs = vec![
        tensor_info("action", FLOAT, &batch_by(1)),
        tensor_info("torque", FLOAT, &batch_by(1)),
    ];
    let mut meta = vec![
        ("algo", model.algo.name().to_string()),
        ("env", model.env_name().to_string()),
        ("max_torque", format!("{:?}", model.max_torque)),
        ("source", source.to_string()),
    ];
    if let Some(s) = &model.switch {
        let logit = g.dense("gate", &s.gate, "obs".to_string());
        g.node("Sigmoid", &[&logit], "gate", &[]);
        outputs.push(tensor_info("gate", FLOAT, &batch_by(1)));
        let list = |v: &[f64]| {
            v.iter()
                .map(|x| format!("{x:?}"))
                .collect::<Vec<_>>()
                .join(",")
        };
        meta.extend([
            ("hysteresis_on", format!("{:?}", s.on)),
            ("hysteresis_off", format!("{:?}", s.off)),
            ("lqr_K", list(&s.gain)),
            ("lqr_goal", list(&s.goal)),
            ("dt", format!("{:?}", s.dt)),
            ("substeps", s.substeps.to_string()),
            (
                "switch",
                "LQR in charge when gate > hysteresis_on, hands back when gate < hysteresis_off; \
                 the LQR u = -K (obs - goal), clipped to max_torque, is evaluated every substep \
                 on the wrapped observation"
                    .to_string(),
            ),
        ]);
    }
    let doc = format!(
        "Deterministic {} policy ({}) exported by ssac {}: obs [batch, {o}] -> action in [-1, 1], \
         torque = max_torque * action (N m){}",
        model.algo.name(),
        model.env_name(),
        env!("CARGO_PKG_VERSION"),
        if model.switch.is_some() {
            "; gate = G(s)"
        } else {
            ""
        }
    );
    ModelProto {
        ir_version: IR_VERSION,
        opset_import: vec![OperatorSetIdProto {
            domain: String::new(),
            version: OPSET,
        }],
        producer_name: "ssac".into(),
        producer_version: env!("CARGO_PKG_VERSION").into(),
        doc_string: doc,
        graph: Some(GraphProto {
            node: g.nodes,
            name: format!("{}_policy", model.algo.name()),
            initializer: g.init,
            input: vec![tensor_info("obs", FLOAT, &batch_by(o))],
            output: outputs,
        }),
        metadata_props: meta
            .into_iter()
            .map(|(k, v)| StringStringEntryProto {
                key: k.to_string(),
                value: v,
            })
            .collect(),
    }
}
