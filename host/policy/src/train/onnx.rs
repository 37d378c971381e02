//! Writes a trained [`Mlp`] as an ONNX velocity graph (candle cannot export): the graph in
//! [`super::mlp`]'s diagram, ops Reshape, MatMul, Sin, Cos, Concat, Add, Relu, opset 17.

use prost::Message;

use super::mlp::{Mlp, frequencies};
use super::onnx_proto::*;

/// Tensor names of the exported velocity graph (what its `policy.toml` declares).
pub const X: &str = "x";
pub const TIME: &str = "time";
pub const CONTEXT: &str = "context";
pub const VELOCITY: &str = "velocity";

fn node(op: &str, inputs: &[&str], output: &str) -> NodeProto {
    NodeProto {
        input: inputs.iter().map(|s| s.to_string()).collect(),
        output: vec![output.to_string()],
        name: format!("{op}_{output}"),
        op_type: op.to_string(),
        attribute: vec![],
    }
}

fn floats(name: &str, dims: &[usize], data: Vec<f32>) -> TensorProto {
    TensorProto {
        dims: dims.iter().map(|&d| d as i64).collect(),
        data_type: FLOAT,
        float_data: data,
        name: name.to_string(),
        ..Default::default()
    }
}

fn int64s(name: &str, data: Vec<i64>) -> TensorProto {
    TensorProto {
        dims: vec![data.len() as i64],
        data_type: INT64,
        int64_data: data,
        name: name.to_string(),
        ..Default::default()
    }
}

/// A float tensor input/output with a symbolic batch dimension.
fn value(name: &str, dims: &[usize]) -> ValueInfoProto {
    let mut dim = vec![Dimension {
        value: Some(DimensionValue::DimParam("batch".into())),
    }];
    dim.extend(dims.iter().map(|&d| Dimension {
        value: Some(DimensionValue::DimValue(d as i64)),
    }));
    ValueInfoProto {
        name: name.to_string(),
        r#type: Some(TypeProto {
            tensor_type: Some(TensorTypeProto {
                elem_type: FLOAT,
                shape: Some(TensorShapeProto { dim }),
            }),
        }),
    }
}

/// The serialised ONNX model of `mlp`'s velocity field.
pub fn export_velocity(mlp: &Mlp) -> candle_core::Result<Vec<u8>> {
    let s = mlp.shape;
    let n = s.horizon * s.action_dim;
    let mut nodes = vec![
        node("Reshape", &[X, "flat_shape"], "x_flat"),
        node("MatMul", &[TIME, "freq"], "phase"),
        node("Sin", &["phase"], "phase_sin"),
        node("Cos", &["phase"], "phase_cos"),
    ];
    let mut concat = node(
        "Concat",
        &["x_flat", "phase_sin", "phase_cos", CONTEXT],
        "h0",
    );
    concat.attribute.push(AttributeProto {
        name: "axis".into(),
        i: 1,
        r#type: ATTRIBUTE_INT,
    });
    nodes.push(concat);
    let mut init = vec![
        int64s("flat_shape", vec![-1, n as i64]),
        int64s("out_shape", vec![-1, s.horizon as i64, s.action_dim as i64]),
        floats("freq", &[1, s.frequencies], frequencies(s.frequencies)),
    ];
    let layers = mlp.export_layers()?;
    let last = layers.len().saturating_sub(1);
    let mut h = "h0".to_string();
    for (i, layer) in layers.into_iter().enumerate() {
        let (wn, bn) = (format!("w{i}"), format!("b{i}"));
        init.push(floats(&wn, &[layer.fan_in, layer.fan_out], layer.weight));
        init.push(floats(&bn, &[layer.fan_out], layer.bias));
        let (mm, add) = (format!("mm{i}"), format!("add{i}"));
        nodes.push(node("MatMul", &[&h, &wn], &mm));
        nodes.push(node("Add", &[&mm, &bn], &add));
        h = if i < last {
            let relu = format!("h{}", i + 1);
            nodes.push(node("Relu", &[&add], &relu));
            relu
        } else {
            add
        };
    }
    nodes.push(node("Reshape", &[&h, "out_shape"], VELOCITY));
    let graph = GraphProto {
        node: nodes,
        name: "hymes_velocity".into(),
        initializer: init,
        input: vec![
            value(X, &[s.horizon, s.action_dim]),
            value(TIME, &[1]),
            value(CONTEXT, &[s.context_dim]),
        ],
        output: vec![value(VELOCITY, &[s.horizon, s.action_dim])],
    };
    let model = ModelProto {
        ir_version: 8,
        opset_import: vec![OperatorSetIdProto {
            domain: String::new(),
            version: 17,
        }],
        producer_name: "hymes-policy".into(),
        producer_version: env!("CARGO_PKG_VERSION").into(),
        doc_string: "flow-matching velocity field v(x, time, context)".into(),
        graph: Some(graph),
    };
    Ok(model.encode_to_vec())
}
