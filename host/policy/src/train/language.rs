//! Language conditioning in training: a learned embedding table over the vocabulary, mean-pooled
//! over an instruction's non-pad tokens and concatenated to the normalised observation as the
//! velocity network's context, and its export as the encoder graph.
//!
//! ```text
//! tokens [B,L] int64 -> Gather(table [V,E]) [B,L,E] --x mask (tokens > 0) --> ReduceSum / max(count, 1) --+
//! observation [B,O] (normalised) -------------------------------------------------------------------------+--> Concat = context [B, O+E]
//! ```
//!
//! Pooling is a matrix product in training: each example's bag of tokens (1/n on each of its n
//! non-pad ids) times the table. What each example is conditioned on is drawn per example:
//! its stage's sub-instruction (share `stage_label_share`, when the step has one) or the task
//! instruction. Tokens are replaced by `<unk>` at random (`token_dropout`; number tokens at
//! `number_dropout`), so `<unk>` learns to stand for a word, a count in particular, the policy was
//! not told. A token that never reached the network in training keeps no embedding of its own:
//! the export writes `<unk>`'s row for it, so an unseen count ("3") reads as an unspecified one.

use candle_core::{Device, Tensor, Var};
use serde::{Deserialize, Serialize};

use super::onnx_proto::*;
use crate::language::{PAD_ID, UNK_ID, Vocabulary};
use crate::rng::Rng;

/// Tensor names of the exported encoder graph.
pub const OBSERVATION: &str = "observation";
pub const TOKENS: &str = "tokens";
/// The file of the vocabulary in a policy folder.
pub const VOCABULARY_FILE: &str = "vocab.txt";

/// Language settings of a training run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LanguageConfig {
    /// The tokens, `<pad>` and `<unk>` first (a [`Vocabulary`]'s file lines).
    pub vocabulary: Vec<String>,
    /// Token ids per instruction.
    pub max_tokens: usize,
    /// Width of a token's embedding.
    pub embedding_dim: usize,
    /// Chance that a word is replaced by `<unk>` in a training example.
    pub token_dropout: f64,
    /// The same for number tokens (digits, number words, once, twice).
    pub number_dropout: f64,
    /// Share of examples conditioned on their stage's sub-instruction (the rest, and the steps
    /// without one, on the task instruction).
    pub stage_label_share: f64,
    /// A stage-conditioned example is told the sub-instruction of a step up to this many steps
    /// earlier (drawn uniformly in 0..=lag): the stage labels switch the moment the scorer's check
    /// first holds, while a program (and the oracle's vote over the same truth) switches some
    /// control steps later, so the policy must have seen the earlier stage's words in the states
    /// just past the switch. 0: the label of the step itself (and no random draw).
    #[serde(default)]
    pub stage_label_lag: usize,
}

impl LanguageConfig {
    pub(crate) fn check(&self) -> Result<Vocabulary, String> {
        let text = self.vocabulary.join("\n");
        let vocabulary = Vocabulary::parse(&text).map_err(|e| format!("vocabulary: {e}"))?;
        if self.max_tokens == 0 || self.embedding_dim == 0 {
            return Err("language: max_tokens and embedding_dim must be positive".into());
        }
        for (name, p) in [
            ("token_dropout", self.token_dropout),
            ("number_dropout", self.number_dropout),
            ("stage_label_share", self.stage_label_share),
        ] {
            if !(0.0..=1.0).contains(&p) {
                return Err(format!("language: {name} must be in 0..=1, got {p}"));
            }
        }
        Ok(vocabulary)
    }
}

/// The step whose sub-instruction labels an example cut at `step`: `step` itself, or with
/// `lag` > 0 a step drawn uniformly among the `lag` before it and itself (never before the
/// episode's start, never after `step`).
pub(crate) fn label_step(step: usize, lag: usize, rng: &mut Rng) -> usize {
    if lag == 0 {
        return step;
    }
    step.saturating_sub(rng.below(lag + 1))
}

/// Whether a word is a count: digits, a number word one..nine, an ordinal, once, twice.
pub fn is_number_word(word: &str) -> bool {
    const WORDS: [&str; 20] = [
        "one", "two", "three", "four", "five", "six", "seven", "eight", "nine", "once", "twice",
        "first", "second", "third", "fourth", "fifth", "sixth", "seventh", "eighth", "ninth",
    ];
    (!word.is_empty() && word.bytes().all(|b| b.is_ascii_digit())) || WORDS.contains(&word)
}

/// The learned table and what the export needs to know of it.
#[derive(Debug)]
pub struct Embedding {
    pub vocabulary: Vocabulary,
    pub max_tokens: usize,
    /// [V, E], zero-initialised.
    pub table: Var,
    /// Tokens that reached the network in some training example.
    pub seen: Vec<bool>,
    number: Vec<bool>,
}

impl Embedding {
    pub(crate) fn new(
        vocabulary: Vocabulary,
        max_tokens: usize,
        dim: usize,
    ) -> candle_core::Result<Self> {
        let v = vocabulary.len();
        let number = (0..v as i64)
            .map(|id| vocabulary.token(id).is_some_and(is_number_word))
            .collect();
        Ok(Self {
            table: Var::zeros((v, dim), candle_core::DType::F32, &Device::Cpu)?,
            seen: vec![false; v],
            number,
            vocabulary,
            max_tokens,
        })
    }

    pub fn dim(&self) -> usize {
        self.table.as_tensor().dims().get(1).copied().unwrap_or(0)
    }

    pub(crate) fn encode(&self, text: &str) -> Vec<i64> {
        self.vocabulary.encode(text, self.max_tokens)
    }

    /// Adds one example's bag (ids after dropout, 1/n each over the n non-pad ones) to `row`.
    pub(crate) fn bag(
        &mut self,
        ids: &[i64],
        config: &LanguageConfig,
        rng: &mut Rng,
        row: &mut [f32],
    ) {
        let mut kept = Vec::with_capacity(ids.len());
        for &id in ids.iter().filter(|&&id| id != PAD_ID) {
            let number = self.number.get(id as usize).copied().unwrap_or(false);
            let p = if number {
                config.number_dropout
            } else {
                config.token_dropout
            };
            kept.push(if rng.uniform() < p { UNK_ID } else { id });
        }
        let n = kept.len().max(1) as f32;
        for id in kept {
            if let Some(seen) = self.seen.get_mut(id as usize) {
                *seen = true;
                row[id as usize] += 1.0 / n;
            }
        }
    }

    /// The exported table: rows of tokens never seen in training are `<unk>`'s.
    pub fn export_table(&self) -> candle_core::Result<Vec<f32>> {
        let (v, e) = self.table.as_tensor().dims2()?;
        let mut table: Vec<f32> = self.table.as_tensor().flatten_all()?.to_vec1()?;
        let unk: Vec<f32> = table[UNK_ID as usize * e..(UNK_ID as usize + 1) * e].to_vec();
        for id in 0..v {
            if !self.seen[id] && id != PAD_ID as usize {
                table[id * e..(id + 1) * e].copy_from_slice(&unk);
            }
        }
        Ok(table)
    }

    /// The pooled embedding of each bag row ([B, V] times the table).
    pub(crate) fn pool(&self, bags: &[f32], batch: usize) -> candle_core::Result<Tensor> {
        let v = self.vocabulary.len();
        Tensor::from_slice(bags, (batch, v), &Device::Cpu)?.matmul(self.table.as_tensor())
    }
}

fn node(op: &str, inputs: &[&str], output: &str, attributes: &[(&str, i64)]) -> NodeProto {
    NodeProto {
        input: inputs.iter().map(|s| s.to_string()).collect(),
        output: vec![output.to_string()],
        name: format!("{op}_{output}"),
        op_type: op.to_string(),
        attribute: attributes
            .iter()
            .map(|(name, i)| AttributeProto {
                name: name.to_string(),
                i: *i,
                r#type: ATTRIBUTE_INT,
            })
            .collect(),
    }
}

fn value(name: &str, elem_type: i32, dims: &[usize]) -> ValueInfoProto {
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
                elem_type,
                shape: Some(TensorShapeProto { dim }),
            }),
        }),
    }
}

/// The serialised ONNX encoder: (observation [B,O], tokens [B,L]) -> context [B, O+E] (module
/// diagram), opset 17.
pub fn export_encoder(
    embedding: &Embedding,
    observation_dim: usize,
    context: &str,
) -> candle_core::Result<Vec<u8>> {
    let (v, e) = embedding.table.as_tensor().dims2()?;
    let l = embedding.max_tokens;
    let int64s = |name: &str, dims: Vec<i64>, data: Vec<i64>| TensorProto {
        dims,
        data_type: INT64,
        int64_data: data,
        name: name.to_string(),
        ..Default::default()
    };
    let floats = |name: &str, dims: Vec<i64>, data: Vec<f32>| TensorProto {
        dims,
        data_type: FLOAT,
        float_data: data,
        name: name.to_string(),
        ..Default::default()
    };
    let nodes = vec![
        node("Gather", &["table", TOKENS], "embedded", &[("axis", 0)]),
        node("Greater", &[TOKENS, "pad_id"], "is_word", &[]),
        node("Cast", &["is_word"], "mask", &[("to", i64::from(FLOAT))]),
        node("Unsqueeze", &["mask", "axis_2"], "mask3", &[]),
        node("Mul", &["embedded", "mask3"], "masked", &[]),
        node(
            "ReduceSum",
            &["masked", "axis_1"],
            "summed",
            &[("keepdims", 0)],
        ),
        node(
            "ReduceSum",
            &["mask", "axis_1"],
            "count",
            &[("keepdims", 1)],
        ),
        node("Max", &["count", "one"], "count1", &[]),
        node("Div", &["summed", "count1"], "pooled", &[]),
        node("Concat", &[OBSERVATION, "pooled"], context, &[("axis", 1)]),
    ];
    let initializer = vec![
        floats("table", vec![v as i64, e as i64], embedding.export_table()?),
        int64s("pad_id", vec![], vec![PAD_ID]),
        int64s("axis_1", vec![1], vec![1]),
        int64s("axis_2", vec![1], vec![2]),
        floats("one", vec![], vec![1.0]),
    ];
    let graph = GraphProto {
        node: nodes,
        name: "hymes_encoder".into(),
        initializer,
        input: vec![
            value(OBSERVATION, FLOAT, &[observation_dim]),
            value(TOKENS, INT64, &[l]),
        ],
        output: vec![value(context, FLOAT, &[observation_dim + e])],
    };
    let model = ModelProto {
        ir_version: 8,
        opset_import: vec![OperatorSetIdProto {
            domain: String::new(),
            version: 17,
        }],
        producer_name: "hymes-policy".into(),
        producer_version: env!("CARGO_PKG_VERSION").into(),
        doc_string: "observation and instruction tokens -> context, once per chunk".into(),
        graph: Some(graph),
    };
    use prost::Message;
    Ok(model.encode_to_vec())
}
