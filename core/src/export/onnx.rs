//! The policy as an ONNX model (opset 13): `Sub` and `Mul` for the input normalisation, then
//! `Gemm` (with `transB = 1`, weights stored as `(outputs, inputs)` exactly as in the policy
//! file) and `Relu` per layer. Input `obs` is `[batch, 5]` float, output `logits` is
//! `[batch, 3]`; the action is the argmax (ties to the lowest index).
//!
//! [`Batch::One`] is the form VNN-COMP tools such as Marabou parse: the batch is fixed at 1; the
//! offset is subtracted as an `Add` of its negation with the input's shape `[1, 5]` (no
//! element-wise operation broadcasts, and maraboupy 2.0 adds where it should subtract a
//! constant); and the scale is a `Gemm` by the diagonal matrix of the scales (Marabou
//! multiplies by scalars only). `v + (-o)` is `v - o` exactly, a diagonal product rounds like
//! the element-wise one (the other terms add exact zeros), and the normalisation is not folded
//! into the first layer's weights, so both models compute what fmrl's forward pass computes,
//! rounding for rounding.
//!
//! The protobuf is written directly (the schema is small and stable): field numbers follow
//! onnx.proto (ModelProto, GraphProto, NodeProto, TensorProto, ValueInfoProto).

use crate::policy::Policy;

/// ONNX IR version written.
pub const IR_VERSION: u64 = 8;
/// Default-domain opset version written.
pub const OPSET: u64 = 13;

#[derive(Default)]
struct Message(Vec<u8>);

impl Message {
    fn varint(&mut self, mut v: u64) {
        while v >= 0x80 {
            self.0.push((v as u8) | 0x80);
            v >>= 7;
        }
        self.0.push(v as u8);
    }
    fn key(&mut self, field: u32, wire: u8) {
        self.varint(u64::from(field) << 3 | u64::from(wire));
    }
    fn int(&mut self, field: u32, v: u64) -> &mut Self {
        self.key(field, 0);
        self.varint(v);
        self
    }
    fn bytes(&mut self, field: u32, b: &[u8]) -> &mut Self {
        self.key(field, 2);
        self.varint(b.len() as u64);
        self.0.extend_from_slice(b);
        self
    }
    fn string(&mut self, field: u32, s: &str) -> &mut Self {
        self.bytes(field, s.as_bytes())
    }
    fn message(&mut self, field: u32, m: &Message) -> &mut Self {
        self.bytes(field, &m.0)
    }
}

const FLOAT: u64 = 1;
const ATTRIBUTE_INT: u64 = 2;

fn tensor(name: &str, dims: &[usize], values: &[f32]) -> Message {
    let mut t = Message::default();
    for &d in dims {
        t.int(1, d as u64);
    }
    t.int(2, FLOAT).string(8, name);
    let raw: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
    t.bytes(9, &raw);
    t
}

fn node(op: &str, name: &str, inputs: &[&str], output: &str, trans_b: bool) -> Message {
    let mut n = Message::default();
    for i in inputs {
        n.string(1, i);
    }
    n.string(2, output).string(3, name).string(4, op);
    if trans_b {
        let mut attr = Message::default();
        attr.string(1, "transB").int(3, 1).int(20, ATTRIBUTE_INT);
        n.message(5, &attr);
    }
    n
}

/// The batch dimension of an exported model.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Batch {
    /// A symbolic batch dimension (`batch`): any number of rows per run.
    Any,
    /// One row per run, and no broadcasting (what VNN-COMP tools parse).
    One,
}

fn value_info(name: &str, width: usize, rows: Batch) -> Message {
    let mut batch = Message::default();
    match rows {
        Batch::Any => batch.string(2, "batch"),
        Batch::One => batch.int(1, 1),
    };
    let mut features = Message::default();
    features.int(1, width as u64);
    let mut shape = Message::default();
    shape.message(1, &batch).message(1, &features);
    let mut tensor_type = Message::default();
    tensor_type.int(1, FLOAT).message(2, &shape);
    let mut ty = Message::default();
    ty.message(1, &tensor_type);
    let mut info = Message::default();
    info.string(1, name).message(2, &ty);
    info
}

/// The ONNX bytes of `policy`, with a batch dimension of `rows`.
pub fn to_onnx(policy: &Policy, rows: Batch) -> Vec<u8> {
    let net = &policy.net;
    let inputs = net.input_dim();
    let mut graph = Message::default();
    let (centre, scale) = match rows {
        Batch::Any => (
            node("Sub", "normalise_offset", &["obs", "input_offset"], "centred", false),
            node("Mul", "normalise_scale", &["centred", "input_scale"], "h0", false),
        ),
        Batch::One => (
            node("Add", "normalise_offset", &["obs", "input_offset_negated"], "centred", false),
            node(
                "Gemm",
                "normalise_scale",
                &["centred", "input_scale", "input_scale_bias"],
                "h0",
                true,
            ),
        ),
    };
    graph.message(1, &centre);
    graph.message(1, &scale);
    let last = net.layers().len() - 1;
    for (l, _) in net.layers().iter().enumerate() {
        let (w, b) = (format!("W{l}"), format!("b{l}"));
        let input = format!("h{l}");
        let pre = if l == last { "logits".to_string() } else { format!("z{l}") };
        graph.message(1, &node("Gemm", &format!("dense{l}"), &[&input, &w, &b], &pre, true));
        if l < last {
            graph.message(
                1,
                &node("Relu", &format!("relu{l}"), &[&pre], &format!("h{}", l + 1), false),
            );
        }
    }
    graph.string(2, &format!("fmrl_policy_v{}", policy.version));
    match rows {
        Batch::Any => {
            graph.message(5, &tensor("input_offset", &[inputs], net.input_offset()));
            graph.message(5, &tensor("input_scale", &[inputs], net.input_scale()));
        }
        Batch::One => {
            let negated: Vec<f32> = net.input_offset().iter().map(|o| -o).collect();
            graph.message(5, &tensor("input_offset_negated", &[1, inputs], &negated));
            let mut diagonal = vec![0.0f32; inputs * inputs];
            for (d, &s) in net.input_scale().iter().enumerate() {
                diagonal[d * inputs + d] = s;
            }
            graph.message(5, &tensor("input_scale", &[inputs, inputs], &diagonal));
            graph.message(5, &tensor("input_scale_bias", &[inputs], &vec![0.0; inputs]));
        }
    }
    for (l, layer) in net.layers().iter().enumerate() {
        let (rows, cols) = layer.weights.dim();
        let w: Vec<f32> = layer.weights.iter().copied().collect();
        let b: Vec<f32> = layer.bias.iter().copied().collect();
        graph.message(5, &tensor(&format!("W{l}"), &[rows, cols], &w));
        graph.message(5, &tensor(&format!("b{l}"), &[rows], &b));
    }
    graph.message(11, &value_info("obs", inputs, rows));
    graph.message(12, &value_info("logits", net.output_dim(), rows));
    let mut opset = Message::default();
    opset.string(1, "").int(2, OPSET);
    let mut model = Message::default();
    model
        .int(1, IR_VERSION)
        .string(2, "fmrl")
        .string(3, env!("CARGO_PKG_VERSION"))
        .message(7, &graph)
        .message(8, &opset);
    model.0
}
