//! `hymes lineage`: from one artifact back through its parents. A manifest's `parent` is an
//! artifact digest (what signatures cover), not a registry address, so each parent is looked up
//! among the repository's tags by the `dev.hymes.artifact-digest` annotation `push` writes. The
//! walk stops at an artifact without a parent, at a parent the repository does not hold (reported),
//! at a cycle, or after [`MAX_GENERATIONS`].

use hymes_artifact::{Artifact, Digest};

use crate::cache::{Cache, Pulled, pull};
use crate::client::{Client, Options};
use crate::layout::ARTIFACT_DIGEST;
use crate::{Reference, RegistryError};

/// The most generations walked.
pub const MAX_GENERATIONS: usize = 256;

/// One artifact of the history.
#[derive(Debug, Clone)]
pub struct Generation {
    pub pulled: Pulled,
    pub artifact: Artifact,
}

/// The history, newest first.
#[derive(Debug, Clone)]
pub struct Lineage {
    pub generations: Vec<Generation>,
    /// A parent digest the repository holds no artifact for.
    pub missing_parent: Option<Digest>,
}

/// Walk `reference`'s parents through its repository.
pub fn lineage(
    reference: &Reference,
    options: &Options,
    cache: Option<&Cache>,
) -> Result<Lineage, RegistryError> {
    let mut generations: Vec<Generation> = Vec::new();
    let mut next = Some(reference.clone());
    let mut index: Option<Vec<(Digest, Reference)>> = None;
    while let Some(at) = next.take() {
        let pulled = pull(&at, options, cache)?;
        let artifact = Artifact::read(&pulled.bytes)?;
        let parent = artifact.manifest.as_ref().and_then(|m| m.parent);
        let seen = generations
            .iter()
            .any(|g| g.artifact.digest == artifact.digest);
        generations.push(Generation { pulled, artifact });
        let Some(parent) = parent else { break };
        if seen || generations.len() >= MAX_GENERATIONS {
            break;
        }
        let index = match &mut index {
            Some(index) => index,
            None => index.insert(tag_index(reference, options)?),
        };
        match index.iter().find(|(d, _)| *d == parent) {
            Some((_, r)) => next = Some(r.clone()),
            None => {
                return Ok(Lineage {
                    generations,
                    missing_parent: Some(parent),
                });
            }
        }
    }
    Ok(Lineage {
        generations,
        missing_parent: None,
    })
}

/// Artifact digest -> digest-pinned reference, for every tag of the repository.
fn tag_index(
    reference: &Reference,
    options: &Options,
) -> Result<Vec<(Digest, Reference)>, RegistryError> {
    let client = Client::new(reference, options)?;
    let mut index = Vec::new();
    for tag in client.tags(reference)? {
        let tagged = reference.with_tag(&tag);
        let resolved = client.resolve(&tagged)?;
        if let Some(digest) = resolved
            .manifest
            .annotations
            .get(ARTIFACT_DIGEST)
            .and_then(|d| d.parse().ok())
        {
            index.push((digest, tagged.at_digest(resolved.digest)));
        }
    }
    Ok(index)
}
