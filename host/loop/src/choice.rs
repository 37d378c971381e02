//! Choosing the VLM by name (`--vlm`): `simulated`, `none` or `openai:<url>`.
//!
//! `openai:<url>` asks an OpenAI-compatible chat-completions server at `<url>` (e.g.
//! `openai:http://127.0.0.1:8080/v1`); the model name and the API key come from the environment
//! (`HYMES_VLM_MODEL`, `HYMES_VLM_API_KEY`), read through [`VlmEnv`] so callers and tests can pass
//! their own. `https://` anywhere; plain `http://` only to this machine (the key and the frames
//! would travel readable); `HYMES_CA_FILE` names a PEM file of roots to trust instead of
//! Mozilla's (a lab's own CA).

use std::str::FromStr;

use crate::config::VlmBackend;
use crate::openai::{OpenAiConfig, OpenAiVlm};
use crate::vlm::{SimulatedVlm, Vlm, VlmErrorModel};

/// The environment variable naming the model an `openai:` backend asks for.
pub const VLM_MODEL_VAR: &str = "HYMES_VLM_MODEL";
/// The environment variable holding the bearer token an `openai:` backend sends (optional).
pub const VLM_API_KEY_VAR: &str = "HYMES_VLM_API_KEY";

/// What an `openai:` backend takes from the environment.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct VlmEnv {
    /// The model name; None: [`OpenAiConfig::default`]'s.
    pub model: Option<String>,
    /// Sent as `Authorization: Bearer <key>` when set.
    pub api_key: Option<String>,
    /// Roots to trust instead of Mozilla's (`HYMES_CA_FILE`).
    pub ca_file: Option<std::path::PathBuf>,
}

impl VlmEnv {
    /// `HYMES_VLM_MODEL` and `HYMES_VLM_API_KEY` from this process's environment (an empty value
    /// counts as unset).
    pub fn from_process() -> VlmEnv {
        let var = |name: &str| {
            std::env::var(name)
                .ok()
                .filter(|v: &String| !v.trim().is_empty())
        };
        VlmEnv {
            model: var(VLM_MODEL_VAR),
            api_key: var(VLM_API_KEY_VAR),
            ca_file: var(crate::https::CA_FILE_VAR).map(Into::into),
        }
    }
}

/// A `--vlm` text that names no backend.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum VlmChoiceError {
    #[error(
        "unknown VLM {0:?}: expected simulated, none, or openai:<url> (e.g. \
         openai:http://127.0.0.1:8080/v1)"
    )]
    Unknown(String),
    #[error("VLM URL {0}")]
    Https(#[from] crate::https::HttpsError),
}

impl VlmBackend {
    /// Parse a `--vlm` choice, taking an `openai:` backend's model and key from `env`.
    /// `simulated` is the default error model ([`VlmErrorModel::default`]).
    pub fn parse(text: &str, env: &VlmEnv) -> Result<VlmBackend, VlmChoiceError> {
        let text = text.trim();
        match text {
            "simulated" => return Ok(VlmBackend::Simulated(VlmErrorModel::default())),
            "none" => return Ok(VlmBackend::None),
            _ => {}
        }
        let Some(url) = text.strip_prefix("openai:") else {
            return Err(VlmChoiceError::Unknown(text.into()));
        };
        let url = url.trim();
        crate::https::check_url(url)?;
        if let Some(path) = &env.ca_file {
            crate::https::load_roots(path)?;
        }
        let defaults = OpenAiConfig::default();
        Ok(VlmBackend::OpenAi(OpenAiConfig {
            base_url: url.into(),
            model: env.model.clone().unwrap_or(defaults.model.clone()),
            api_key: env.api_key.clone(),
            ca_file: env.ca_file.clone(),
            ..defaults
        }))
    }

    /// A fresh VLM for one episode (`seed`: the simulated VLM's stream); None for
    /// [`VlmBackend::None`].
    pub fn start(&self, seed: u64) -> Option<Box<dyn Vlm>> {
        match self {
            VlmBackend::Simulated(model) => Some(Box::new(SimulatedVlm::new(*model, seed))),
            VlmBackend::OpenAi(config) => Some(Box::new(OpenAiVlm::new(config.clone()))),
            VlmBackend::None => None,
        }
    }
}

/// Parses with [`VlmEnv::from_process`].
impl FromStr for VlmBackend {
    type Err = VlmChoiceError;

    fn from_str(text: &str) -> Result<VlmBackend, VlmChoiceError> {
        VlmBackend::parse(text, &VlmEnv::from_process())
    }
}

/// `simulated`, `none` or `openai:<url>` (the model, the key and the error model are not shown:
/// a report records the error model on its own, and never the key).
impl std::fmt::Display for VlmBackend {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            VlmBackend::Simulated(_) => f.write_str("simulated"),
            VlmBackend::OpenAi(c) => write!(f, "openai:{}", c.base_url),
            VlmBackend::None => f.write_str("none"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn env() -> VlmEnv {
        VlmEnv {
            model: Some("qwen".into()),
            api_key: Some("sekret".into()),
            ca_file: None,
        }
    }

    #[test]
    fn the_three_forms_parse() {
        assert_eq!(
            VlmBackend::parse("simulated", &env()),
            Ok(VlmBackend::Simulated(VlmErrorModel::default()))
        );
        assert_eq!(VlmBackend::parse(" none ", &env()), Ok(VlmBackend::None));
        let Ok(VlmBackend::OpenAi(c)) =
            VlmBackend::parse("openai:http://127.0.0.1:8080/v1", &env())
        else {
            panic!("not an openai backend");
        };
        assert_eq!(c.base_url, "http://127.0.0.1:8080/v1");
        assert_eq!(c.model, "qwen");
        assert_eq!(c.api_key.as_deref(), Some("sekret"));
        assert_eq!(c.timeout, OpenAiConfig::default().timeout);
        // Without the environment: the default model, no key.
        let Ok(VlmBackend::OpenAi(c)) =
            VlmBackend::parse("openai:https://gpu-box/v1", &VlmEnv::default())
        else {
            panic!("not an openai backend");
        };
        assert_eq!(c.model, OpenAiConfig::default().model);
        assert_eq!(c.api_key, None);
        for text in ["simulated", "none", "openai:http://127.0.0.1:8080/v1"] {
            assert_eq!(VlmBackend::parse(text, &env()).unwrap().to_string(), text);
        }
    }

    #[test]
    fn a_bad_form_names_the_accepted_ones() {
        for text in ["gpt", "", "openai", "simulated:0.1"] {
            let e = VlmBackend::parse(text, &env()).unwrap_err();
            assert_eq!(e, VlmChoiceError::Unknown(text.into()));
            let m = e.to_string();
            assert!(
                m.contains("simulated") && m.contains("none") && m.contains("openai:<url>"),
                "{m}"
            );
        }
        for text in [
            "openai:",
            "openai:127.0.0.1:8080",
            "openai:http://",
            "openai:http:///v1",
        ] {
            assert!(
                matches!(
                    VlmBackend::parse(text, &env()),
                    Err(VlmChoiceError::Https(crate::https::HttpsError::Url { .. }))
                ),
                "{text}"
            );
        }
    }

    #[test]
    fn plain_http_to_another_machine_and_other_schemes_are_refused() {
        for (text, says) in [
            ("openai:http://gpu-box:8000/v1", "another machine"),
            ("openai:ftp://host/v1", "uses ftp://"),
        ] {
            let m = VlmBackend::parse(text, &env()).unwrap_err().to_string();
            assert!(m.starts_with("VLM URL ") && m.contains(says), "{m}");
        }
        let bad_ca = VlmEnv {
            ca_file: Some("no/such/ca.pem".into()),
            ..env()
        };
        let m = VlmBackend::parse("openai:https://gpu-box/v1", &bad_ca)
            .unwrap_err()
            .to_string();
        assert!(m.contains("the CA file no/such/ca.pem"), "{m}");
    }

    #[test]
    fn start_makes_the_backend_it_names() {
        assert!(VlmBackend::None.start(0).is_none());
        let mut vlm = VlmBackend::parse("simulated", &env())
            .unwrap()
            .start(3)
            .unwrap();
        vlm.ask(crate::vlm::VlmQuery {
            step: 0,
            asked_at: 0,
            stage: 0,
            question: "q".into(),
            frames: vec![],
            truth: hymes_env::VlmTruth::Visible { done: true },
        });
        assert_eq!(vlm.poll(100).len(), 1);
    }
}
