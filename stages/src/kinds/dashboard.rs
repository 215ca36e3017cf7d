//! `dashboard`: the run, live, in a browser: the camera's pose and the drone's estimate with
//! the band per dimension (as the report plots them), the running statistics with the
//! verdict's intervals, each stage's counts and latencies, and the latest frame with its
//! corners. It serves the page itself on `listen` (see [`crate::dashboard`]); a phone or
//! laptop on the same network needs nothing but a browser.
//!
//! Every input is a viewer's (`latest`), and every thread of the dashboard runs at idle
//! priority: it never holds back the graph, and what it cannot keep up with it skips. The
//! preview is downscaled here at `preview_hz` only; every other frame is passed over
//! without a look.

use std::sync::Arc;

use posewatch_engine::error::StageError;
use posewatch_engine::stage::params::FilePath;
use posewatch_engine::stage::ports::{In, PortSpec};
use posewatch_engine::stage::spec::{BuildContext, StageKind};
use posewatch_engine::stage::{Input, Outputs, StageImpl, Worker};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use serde_inline_default::serde_inline_default;

use crate::dashboard::access::Access;
use crate::dashboard::preview::Previewer;
use crate::dashboard::server::Server;
use crate::dashboard::Blackboard;
use crate::messages::{Corners, DeviationSample, DeviationStats, FrameMeta};

pub const DEVIATIONS: In<DeviationSample> = In::new(0, "deviations");
pub const STATS: In<DeviationStats> = In::new(1, "stats");
pub const FRAMES: In<FrameMeta> = In::new(2, "frames");
pub const CORNERS: In<Corners> = In::new(3, "corners");

/// The parameters of `dashboard`.
#[serde_inline_default]
#[derive(Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct DashboardParams {
    /// IP:PORT the page is served on: 127.0.0.1 for this machine only, 0.0.0.0 for every network this machine is on (a phone's browser then needs the token: see token_file); port 0 takes a free one (the URL is written to dashboard.url in the --out folder)
    #[serde_inline_default("127.0.0.1:8080".into())]
    pub listen: String,
    /// a file holding the token a browser must give (16 or more letters and digits); without it a dashboard beyond loopback makes one for the run and prints the URL that carries it
    #[serde(default)]
    pub token_file: Option<FilePath>,
    /// names this machine is reached by, besides its IP addresses and localhost (such as field-laptop.local): a request naming any other host is refused, so a web page cannot reach the dashboard through a name of its own
    #[serde(default)]
    pub hosts: Vec<String>,
    /// preview frames a second (0: none); each is downscaled once, whatever the camera's rate
    #[serde_inline_default(2.0)]
    pub preview_hz: f64,
    /// the preview's width in pixels (never wider than the frame)
    #[serde_inline_default(320)]
    pub preview_width: u32,
}

pub struct Dashboard {
    board: Arc<Blackboard>,
    server: Server,
    preview: Previewer,
    /// Wall clock minus CLOCK_MONOTONIC, ms: a message's send time as a browser's clock has it.
    wall_minus_mono_ms: f64,
    samples: u64,
    /// Whether this stage's thread has been put at idle priority (on its first message: the
    /// thread that builds a stage is not always the one that runs it).
    gave_way: posewatch_engine::os::priority::GiveWayOnce,
}

impl StageKind for Dashboard {
    const NAME: &'static str = "dashboard";
    const DOC: &'static str = "the run live in a browser: poses and bands, statistics, stages' health, the latest frame (served by the graph on `listen`)";
    const INPUTS: &'static [PortSpec] =
        &[DEVIATIONS.viewer_spec(), STATS.viewer_spec(), FRAMES.viewer_spec(), CORNERS.viewer_spec()];
    const OUTPUTS: &'static [PortSpec] = &[];
    type Params = DashboardParams;

    fn check(p: &DashboardParams) -> Result<(), (&'static str, String)> {
        crate::dashboard::access::check_listen(&p.listen, &p.hosts)?;
        if !(p.preview_hz.is_finite() && (0.0..=30.0).contains(&p.preview_hz)) {
            return Err(("preview_hz", format!("{}: expected 0 to 30 frames a second", p.preview_hz)));
        }
        if !(16..=1920).contains(&p.preview_width) {
            return Err(("preview_width", format!("{}: expected 16 to 1920 pixels", p.preview_width)));
        }
        Ok(())
    }

    fn build(ctx: &BuildContext, p: DashboardParams) -> Result<StageImpl, StageError> {
        let board = Arc::new(Blackboard::new());
        let access = Access::for_listen(&p.listen, p.token_file.as_ref().map(|f| f.as_path()), &p.hosts)
            .map_err(StageError::config)?;
        let token = access.token().map(|t| format!("?token={t}")).unwrap_or_default();
        // The run's name, not its path: the page is for whoever holds the token, the
        // machine's folders are not.
        let run = ctx.out_dir.file_name().map_or(String::new(), |n| n.to_string_lossy().into_owned());
        // A port another program holds may be free on a restart.
        let server =
            Server::start(&p.listen, access, board.clone(), ctx.health.clone(), run).map_err(StageError::device)?;
        let addr = server.addr();
        let url = crate::dashboard::access::local_url("http", addr, &format!("/{token}"));
        let everywhere = if addr.ip().is_unspecified() {
            format!(" (and port {} of this machine's other addresses, with the same ?token=)", addr.port())
        } else {
            String::new()
        };
        eprintln!("dashboard: open {url}{everywhere} in a browser");
        crate::dashboard::access::write_private(&ctx.out_dir.join("dashboard.url"), &format!("{url}\n"))
            .map_err(StageError::output)?;
        let wall_minus_mono_ms = posewatch_engine::os::clock::wall_anchor_ns() as f64 / 1e6;
        let preview = Previewer::new(p.preview_hz, p.preview_width);
        Ok(StageImpl::Worker(Box::new(Dashboard {
            board,
            server,
            preview,
            wall_minus_mono_ms,
            samples: 0,
            gave_way: Default::default(),
        })))
    }
}

impl Worker for Dashboard {
    fn process(&mut self, input: &Input, _out: &mut Outputs) -> Result<(), StageError> {
        // A viewer takes only what the stages leave: on a shared core its preview and its
        // copies wait for them (what it misses meanwhile, its latest queues skip).
        self.gave_way.now("dashboard");
        // When the producer sent it: its last hop.
        let made_ms = input.header.hops().last().map_or(0.0, |h| h.t_out_ns as f64 / 1e6 + self.wall_minus_mono_ms);
        if let Some(s) = input.on(DEVIATIONS)? {
            self.board.push_sample(s, made_ms);
            self.samples += 1;
        } else if let Some(s) = input.on(STATS)? {
            self.board.set_stats(s, made_ms);
        } else if input.port == FRAMES.index {
            let (meta, pixels) = input.read_prefix(FRAMES)?;
            self.preview.frame(meta, pixels, &self.board)?;
        } else if let Some(c) = input.on(CORNERS)? {
            self.preview.corners(c, &self.board);
        }
        Ok(())
    }

    fn finish(&mut self, _out: &mut Outputs) -> Result<(), StageError> {
        self.board.end();
        self.server.stop();
        Ok(())
    }

    fn counters(&self) -> Vec<(&'static str, u64)> {
        vec![("samples", self.samples), ("previews", self.preview.made)]
    }
}
