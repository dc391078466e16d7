//! The in-process backend: the bundle loaded once with the service library, then every take run
//! through the same `Engine` the service uses, on the caller's worker threads.

use std::path::Path;
use std::sync::Arc;

use facedit_service::bundle::Bundle;
use facedit_service::pipeline::{livelink, Animation, ControlCurves, Engine, PipelineError};
use facedit_service::pipeline::edit::EditRequest;
use facedit_service::runtime::Models;
use facedit_service::config::DEFAULT_MAX_EDITS;
use facedit_service::script;
use facedit_proto as proto;

use crate::backend::{Backend, JobError, ModelFacts, Operation, Produced};
use crate::convert;
use crate::tree::{Job, TakeFormat};

/// The pipeline on a loaded bundle; `Engine` is `Send + Sync`, shared by all workers.
pub struct Local {
    engine: Engine,
}

impl Local {
    /// Loads and verifies the bundle in `dir` (checksums, ONNX graphs).
    pub fn load(dir: &Path) -> Result<Self, String> {
        let bundle = Bundle::load(dir).map_err(|e| format!("bundle {}: {e}", dir.display()))?;
        let models = Models::load(dir, &bundle).map_err(|e| format!("models in {}: {e}", dir.display()))?;
        Self::new(bundle, models)
    }

    /// Wraps an already loaded bundle (tests use a synthetic one).
    pub fn new(bundle: Bundle, models: Models) -> Result<Self, String> {
        let engine = Engine::new(Arc::new(bundle), Arc::new(models)).map_err(|e| e.to_string())?;
        Ok(Self { engine })
    }

    fn run(&self, op: &Operation, job: &Job, input: &[u8]) -> Result<(Output, usize), JobError> {
        // synthesize reads control curves, every other operation an animation.
        if let Operation::Synthesize = op {
            let curves = convert::read_curves(input)?;
            let frames = curves.frames.nrows();
            let anim = self.engine.synthesize(&curves).map_err(pipeline)?;
            let anim = match job.out_format {
                TakeFormat::Csv => livelink::synthesized_take(anim),
                TakeFormat::Json => anim,
            };
            return Ok((Output::Anim(anim), frames));
        }
        let anim = read_animation(job.format, input)?;
        let frames = anim.len();
        let out = match op {
            Operation::Clean { strength } => Output::Anim(self.engine.clean(&anim, *strength).map_err(pipeline)?),
            Operation::Controls => Output::Curves(self.engine.controls(&anim).map_err(pipeline)?),
            Operation::Edit(script) => {
                let req = edit_request(script, &self.engine, &anim).map_err(pipeline)?;
                Output::Anim(self.engine.edit(&anim, &req).map_err(pipeline)?)
            }
            Operation::Synthesize => unreachable!("handled above"),
        };
        Ok((out, frames))
    }
}

impl Backend for Local {
    fn model(&self) -> Result<ModelFacts, JobError> {
        let bundle = self.engine.bundle();
        let controls = bundle.controls.iter().map(|c| c.id.clone()).collect();
        let regions = bundle.regions.iter().map(|r| r.name.clone()).collect();
        Ok(ModelFacts { bundle_sha256: bundle.digest.clone(), controls, channels: bundle.channels.clone(), regions })
    }

    fn process(&self, op: &Operation, job: &Job, input: &[u8], _stopped: &dyn Fn() -> bool) -> Result<Produced, JobError> {
        let (output, frames) = self.run(op, job, input)?;
        let bytes = match output {
            Output::Anim(anim) => write_animation(&anim, job.out_format)?,
            Output::Curves(curves) => convert::write_curves(&curves)?,
        };
        Ok(Produced { bytes, frames: Some(frames), bundle_sha256: None })
    }
}

/// What an operation produced, before it is encoded.
enum Output {
    Anim(Animation),
    Curves(ControlCurves),
}

/// Client errors name the field; runtime errors are the pipeline's.
/// An edit script as a pipeline request for `anim`, checked as the service's HTTP edge checks
/// it (the same conversion), so that a script edits the same way in-process and with --server.
fn edit_request(script: &proto::EditRequest, engine: &Engine, anim: &Animation) -> Result<EditRequest, PipelineError> {
    let target = script::EditTarget::of(engine, anim, DEFAULT_MAX_EDITS)?;
    script::edit_request(&script.edits, &script.locks, script::mode(script.mode), &target, "edits")
}

fn pipeline(err: PipelineError) -> JobError {
    match err {
        PipelineError::Invalid { field, message } => JobError::Input(format!("{field}: {message}")),
        other => JobError::Pipeline(other.to_string()),
    }
}

/// Decodes a take: Live Link Face CSV (fps from its timecodes) or a JSON animation.
pub fn read_animation(format: TakeFormat, input: &[u8]) -> Result<Animation, JobError> {
    match format {
        TakeFormat::Csv => {
            let text = std::str::from_utf8(input).map_err(|_| JobError::Input("CSV is not UTF-8".into()))?;
            livelink::parse(text, None).map_err(pipeline)
        }
        TakeFormat::Json => convert::read_animation(input),
    }
}

/// Encodes the output animation in the job's output format.
fn write_animation(anim: &Animation, format: TakeFormat) -> Result<Vec<u8>, JobError> {
    match format {
        TakeFormat::Csv => livelink::write(anim).map(String::into_bytes).map_err(pipeline),
        TakeFormat::Json => convert::write_animation(anim),
    }
}

#[cfg(test)]
#[path = "local/tests.rs"]
mod tests;
