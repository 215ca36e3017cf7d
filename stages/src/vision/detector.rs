//! Board corners. Two OpenCV chessboard detectors, `sb` (findChessboardCornersSB, the
//! default) and `classic` (findChessboardCorners with adaptive threshold and normalisation),
//! both refined by cornerSubPix; and ChArUco boards through [`crate::vision::charuco`]. On the seed's
//! board SB finds 95 % of boards at 3 m where the classic one finds 73 %, and on a frame of
//! grass it gives up in a tenth of the time (BENCHMARKS.md). Whichever runs, the corners
//! leave in the order [`super::orientation`] fixes.
//!
//! Time. Either detector costs 30–60 ms on a 640×480 frame of grass with no board in it
//! (the classic one 450 ms), and neither can be stopped part way. So a video is searched in
//! three ways. While the board moves smoothly, its corners are followed: each is predicted
//! from the last two frames and refined by cornerSubPix alone (well under a millisecond),
//! and kept only if every corner lands near its prediction and the grid keeps its
//! orientation. Otherwise the classic detector runs around where the board was (a few ms),
//! then the chosen one (SB: tens of ms). When it
//! is lost, whole-frame searches are paced by a budget of milliseconds per frame, and a frame
//! that comes when the budget is spent is passed over at once. Detection then costs at most
//! the budget per frame on average, whatever the scene, and a single frame at most one search.
//! Once the board has been gone for a second, a frame that shows the still scene last
//! searched in vain is passed over too, but for every eighth ([`crate::vision::scene`]): a
//! camera on a post then spends a fraction of a millisecond on most empty frames.

use nalgebra::{Matrix3, Vector3};
use opencv::calib3d;
use opencv::core::{Mat, Point2f, Rect, Size, Vector};
use opencv::imgproc;
use opencv::prelude::*;

use super::cv;
use super::local_contrast::LocalContrast;
use super::orientation::canonicalise;
use super::refine::{refine, Refiner};
use super::scene::SceneMemory;
use super::solver::MIN_CORNERS;
use crate::vision::board::Board;
use crate::vision::charuco::Charuco;

/// The detect stage's default for the largest cornerSubPix half-window, pixels.
pub const SUBPIX_HALF_MAX: i32 = 6;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Detector {
    Sb,
    Classic,
}

/// Each detector as a graph file and the command line name it; the first is the default.
pub const DETECTORS: &[(&str, Detector)] = &[("sb", Detector::Sb), ("classic", Detector::Classic)];

/// Why a frame gave no corners.
#[derive(Debug, Clone, PartialEq)]
pub enum Miss {
    NotFound,
    /// Found, but its orientation could not be told (too little contrast between the squares).
    Unoriented(String),
    /// Not searched: the search budget was spent on earlier frames.
    OverBudget,
    /// Not searched: the board has been gone for a while and the frame shows the scene last
    /// searched in vain ([`crate::vision::scene`]).
    Unchanged,
}

/// How a stream of frames is searched. The default (no tracking, no budget) searches every
/// frame whole, as photographs and calibration views need.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Search {
    /// Look around the last detection first.
    pub track: bool,
    /// Before that, follow the last corners by cornerSubPix alone (only while tracking).
    pub follow: bool,
    /// Around the last detection, try the classic detector before the chosen one.
    pub classic_first: bool,
    /// Milliseconds of whole-frame search per frame, on average (0: no limit).
    pub budget_ms: f64,
}

impl Default for Search {
    fn default() -> Self {
        Search { track: false, follow: false, classic_first: false, budget_ms: 0.0 }
    }
}

/// A tracked region is shrunk until its smallest square is about this many pixels.
const TRACK_SQUARE_PX: f32 = 12.0;

/// Followed corners must all have moved since the last frame alike (by one affine map),
/// within a tenth of a square, and never less than this (px): the corners' own noise.
const FOLLOW_SPREAD_PX: f64 = 1.0;

/// SB's second search, on the frame stretched to its local range, runs while the board was
/// found within this many frames, and otherwise on every [`RETRY_EVERY`]th frame missed in a
/// row (the first of them included): an empty frame costs SB two whole-frame searches where
/// the second can only help if a board is there in glare or a hard shadow (measured: 48.7 ms
/// for the first on an empty VGA frame, 56.1 ms for the second). A board that comes into
/// view in the sun after a long absence is found within that many frames.
///
/// After as many misses a stream's frame is searched whole only if its scene changed since
/// the last search in vain ([`crate::vision::scene`]), or on every [`RETRY_EVERY`]th miss.
pub const RECENT_FRAMES: u32 = 30;
const RETRY_EVERY: u32 = 8;

/// How many frames' worth of budget may be saved up: enough for one search after a few
/// passed-over frames, not so much that a burst of searches holds up the stream.
const BUDGET_FRAMES: f64 = 3.0;

/// What each way of finding the board has cost, for the stage's counters.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Tally {
    /// Corners followed from the last frames by cornerSubPix alone.
    pub followed: u64,
    pub tracked: u64,
    pub searched: u64,
    pub over_budget: u64,
    /// SB's second searches, on the frame stretched to its local range.
    pub stretched: u64,
    /// Frames not searched because they showed the scene last searched in vain.
    pub unchanged: u64,
}

impl std::ops::AddAssign for Tally {
    fn add_assign(&mut self, t: Tally) {
        self.followed += t.followed;
        self.tracked += t.tracked;
        self.searched += t.searched;
        self.over_budget += t.over_budget;
        self.stretched += t.stretched;
        self.unchanged += t.unchanged;
    }
}

pub struct CornerFinder {
    /// The grey image of a BGR frame, reused.
    gray: Mat,
    core: Core,
}

/// The finder apart from its grey buffer, so that the buffer can be lent to it.
struct Core {
    board: Board,
    detector: Detector,
    /// Largest half-size of the cornerSubPix window, in pixels.
    subpix_half: i32,
    refiner: Refiner,
    /// Each corner's standard deviation from its refinement, pixels (0: not known).
    sigma: Vec<f32>,
    search: Search,
    corners: Vector<Point2f>,
    /// The lattice index of each corner (0, 1, 2, … for a whole chessboard).
    ids: Vec<u16>,
    /// A ChArUco board's own finder, which takes the place of the chessboard detectors.
    charuco: Option<Charuco>,
    /// Where the board was in the last frame, if it was found there.
    last: Option<Rect>,
    /// The smallest square of the last detection, pixels: how far a tracked view may shrink.
    last_square_px: f32,
    /// A shrunk copy of a tracked region, reused.
    small: Mat,
    /// The image stretched to its local range, for SB's second search.
    contrast: LocalContrast,
    /// Milliseconds of search that may be spent now.
    credit_ms: f64,
    /// Frames in a row in which the board was not found, and whether it ever was: when SB's
    /// second search is worth its cost ([`RECENT_FRAMES`]).
    misses: u32,
    ever_found: bool,
    /// The frame last searched whole in vain, while the board is gone.
    scene: SceneMemory,
    tally: Tally,
    /// The corners of the last two frames, if the board was found in both (oldest first),
    /// for following; and the prediction from them.
    history: [Vector<Point2f>; 2],
    predicted: Vector<Point2f>,
}

impl CornerFinder {
    pub fn new(board: Board, detector: Detector, subpix_half: i32) -> Result<Self, String> {
        CornerFinder::with_search(board, detector, subpix_half, Search::default())
    }

    pub fn with_search(board: Board, detector: Detector, subpix_half: i32, search: Search) -> Result<Self, String> {
        let credit_ms = search.budget_ms * BUDGET_FRAMES;
        let charuco = if board.charuco { Some(Charuco::new(&board)?) } else { None };
        let n = board.corners();
        let history = [Vector::with_capacity(n), Vector::with_capacity(n)];
        let core = Core {
            board,
            detector,
            subpix_half,
            refiner: Refiner::DEFAULT,
            sigma: Vec::with_capacity(n),
            search,
            corners: Vector::with_capacity(n),
            ids: Vec::with_capacity(n),
            charuco,
            last: None,
            last_square_px: 0.0,
            small: Mat::default(),
            contrast: LocalContrast::new()?,
            credit_ms,
            misses: 0,
            ever_found: false,
            scene: SceneMemory::new(),
            tally: Tally::default(),
            history,
            predicted: Vector::with_capacity(n),
        };
        Ok(CornerFinder { gray: Mat::default(), core })
    }

    /// Refines the corners this way instead of [`Refiner::DEFAULT`].
    pub fn refining(mut self, refiner: Refiner) -> Self {
        self.core.refiner = refiner;
        self
    }

    pub fn tally(&self) -> Tally {
        self.core.tally
    }

    /// Finds the board in a grey or BGR image; the corners stay in [`CornerFinder::corners`].
    pub fn find(&mut self, image: &Mat) -> Result<Result<(), Miss>, String> {
        if image.channels() == 3 {
            imgproc::cvt_color(image, &mut self.gray, imgproc::COLOR_BGR2GRAY, 0).map_err(cv)?;
            self.core.find(&self.gray)
        } else {
            self.core.find(image)
        }
    }

    pub fn corners(&self) -> &Vector<Point2f> {
        &self.core.corners
    }

    /// [`CornerFinder::corners`] as plain pairs, for a caller that keeps them past the next
    /// frame (calibration, the study, the benches); a new Vec, so not for a stage's hot path.
    pub fn points(&self) -> Vec<[f32; 2]> {
        self.core.corners.iter().map(|p| [p.x, p.y]).collect()
    }

    /// The lattice index of each of [`CornerFinder::corners`].
    pub fn ids(&self) -> &[u16] {
        &self.core.ids
    }

    /// The standard deviation of each of [`CornerFinder::corners`], pixels, from its
    /// refinement (0: not known, as from cornerSubPix or a ChArUco board).
    pub fn sigma(&self) -> &[f32] {
        &self.core.sigma
    }
}

impl Core {
    fn find(&mut self, gray: &Mat) -> Result<Result<(), Miss>, String> {
        self.ids.clear();
        self.sigma.clear();
        if let Some(charuco) = self.charuco.as_mut() {
            let found = find_charuco(charuco, gray, &mut self.corners, &mut self.ids);
            self.sigma.resize(self.corners.len(), 0.0);
            return found;
        }
        if self.search.track && self.search.follow && self.follow(gray)? {
            self.tally.followed += 1;
            return self.found();
        }
        let located = self.locate(gray)?;
        self.last = None;
        if let Err(miss) = located {
            return Ok(Err(self.missed(miss)));
        }
        // Oriented before it is refined, so that each corner's σ stays with it: the colour
        // check reads square centres, which a detector's unrefined corners find as well.
        if let Err(why) = canonicalise(&mut self.corners, &self.board, gray) {
            return Ok(Err(self.missed(Miss::Unoriented(why))));
        }
        self.refine(gray)?;
        self.found()
    }

    /// Both detectors' corners gain from cornerSubPix with a window of 0.4 of the smallest
    /// square: on rendered frames at 3 m it halves SB's corner error (0.17 → 0.06 px
    /// median); a window wider than half a square reaches the next corner and goes astray.
    /// The refiner's fit, if it has one, starts from there ([`super::refine`]). Returns
    /// cornerSubPix's half-window, pixels.
    fn refine(&mut self, gray: &Mat) -> Result<i32, String> {
        let square = self.smallest_square();
        let half = ((0.4 * square).round() as i32).clamp(2, self.subpix_half);
        refine(self.refiner, gray, &mut self.corners, self.board.cols as usize, square, half, &mut self.sigma)?;
        Ok(half)
    }

    /// The board is not found in this frame.
    fn missed(&mut self, miss: Miss) -> Miss {
        self.corners.clear();
        self.sigma.clear();
        self.history[1].clear();
        self.misses = self.misses.saturating_add(1);
        miss
    }

    /// Whether SB's second, stretched search is worth its cost on this frame ([`RECENT_FRAMES`]).
    fn stretch(&self) -> bool {
        (self.ever_found && self.misses < RECENT_FRAMES) || self.misses.is_multiple_of(RETRY_EVERY)
    }

    /// Whether this frame may go unsearched if its scene is unchanged ([`RECENT_FRAMES`]).
    fn may_pass_over(&self) -> bool {
        self.search.track && self.misses >= RECENT_FRAMES && !self.misses.is_multiple_of(RETRY_EVERY)
    }

    /// The board is found: remember where, for the next frame.
    fn found(&mut self) -> Result<Result<(), Miss>, String> {
        self.misses = 0;
        self.ever_found = true;
        self.scene.forget();
        self.last = Some(self.bounding_box());
        self.last_square_px = self.smallest_square();
        self.ids.clear();
        self.ids.extend(0..self.corners.len() as u16);
        self.history.swap(0, 1);
        self.history[1].clear();
        for p in self.corners.iter() {
            self.history[1].push(p);
        }
        Ok(Ok(()))
    }

    /// Follows the corners of the last two frames into this one: each predicted at constant
    /// velocity and refined by cornerSubPix. Kept only if every refined corner stayed within
    /// the refinement's window of its prediction (beyond it, cornerSubPix has run off to
    /// something else), all moved alike, and the grid passes the orientation check with its
    /// first corner where it was; else the detector decides. How fast the board moves does
    /// not matter, only how well it was predicted: a lattice predicted a whole square off
    /// converges onto the neighbouring corners, and then its outer ring of squares runs over
    /// the board's white margin and fails [`canonicalise`]'s colour check (tested).
    fn follow(&mut self, gray: &Mat) -> Result<bool, String> {
        let n = self.board.corners();
        let (old, last) = (&self.history[0], &self.history[1]);
        // A prediction needs the board's velocity, so two frames before this one. From one
        // frame alone the board is predicted still; on a smeared, moving board cornerSubPix can
        // then stay where it started and pass every check below, giving the last frame's
        // corners at this frame's time (measured: 3 cm off at 2 m on a field-look hand-held
        // session, in the frame after each chunk's first of `study accuracy`).
        if last.len() != n || old.len() != n || self.last_square_px <= 0.0 {
            return Ok(false);
        }
        let square = self.last_square_px;
        self.predicted.clear();
        for k in 0..n {
            let p = last.get(k).map_err(cv)?;
            let v = p - old.get(k).map_err(cv)?;
            self.predicted.push(p + v);
        }
        let (w, h) = (gray.cols() as f32, gray.rows() as f32);
        if self.predicted.iter().any(|p| p.x < 2.0 || p.y < 2.0 || p.x > w - 3.0 || p.y > h - 3.0) {
            return Ok(false);
        }
        self.corners.clear();
        for p in self.predicted.iter() {
            self.corners.push(p);
        }
        let half = self.refine(gray)?;
        // Each corner must land within the window it was refined in, and all must have moved
        // alike since the last frame, as a board's image moves between frames (to first
        // order, one affine map); a corner that slid onto an occluder's edge or a neighbour
        // moves unlike the rest.
        let tolerance = (half as f64).max(1.5);
        let spread = (0.1 * square as f64).max(FOLLOW_SPREAD_PX);
        let (mut ata, mut atx, mut aty) = (Matrix3::<f64>::zeros(), Vector3::<f64>::zeros(), Vector3::<f64>::zeros());
        for k in 0..n {
            let c = self.corners.get(k).map_err(cv)?;
            if !((c - self.predicted.get(k).map_err(cv)?).norm() <= tolerance) {
                return Ok(false);
            }
            let p = self.history[1].get(k).map_err(cv)?;
            let d = c - p;
            let a = Vector3::new(p.x as f64, p.y as f64, 1.0);
            ata += a * a.transpose();
            atx += a * d.x as f64;
            aty += a * d.y as f64;
        }
        let Some(inv) = ata.try_inverse() else { return Ok(false) };
        let (fx, fy) = (inv * atx, inv * aty);
        for k in 0..n {
            let (c, p) = (self.corners.get(k).map_err(cv)?, self.history[1].get(k).map_err(cv)?);
            let a = Vector3::new(p.x as f64, p.y as f64, 1.0);
            let (rx, ry) = ((c.x - p.x) as f64 - fx.dot(&a), (c.y - p.y) as f64 - fy.dot(&a));
            if rx.hypot(ry) > spread {
                return Ok(false);
            }
        }
        let first = self.corners.get(0).map_err(cv)?;
        Ok(canonicalise(&mut self.corners, &self.board, gray).is_ok() && self.corners.get(0).map_err(cv)? == first)
    }

    /// Runs the detector around the last detection, then (budget allowing) on the whole frame.
    fn locate(&mut self, gray: &Mat) -> Result<Result<(), Miss>, String> {
        let whole = Rect::new(0, 0, gray.cols(), gray.rows());
        if self.search.track {
            if let Some(last) = self.last {
                // The board may move by half its size between frames, and turn.
                let (mx, my) = ((last.width / 2).max(24), (last.height / 2).max(24));
                let roi = Rect::new(last.x - mx, last.y - my, last.width + 2 * mx, last.height + 2 * my) & whole;
                // A big board is found as well at a lower resolution, and much sooner: the
                // region shrinks until its squares are ~12 px; cornerSubPix then works at full
                // resolution. It is what keeps 1280x720 at 30 frames a second.
                let shrink = (self.last_square_px / TRACK_SQUARE_PX).floor().clamp(1.0, 4.0) as i32;
                // The classic detector first: on a window the board fills it costs 2-6 ms where
                // SB costs 35-60 ms (BENCHMARKS.md), and its corners, once refined, are the
                // same. It is weaker on small, noisy, low-contrast boards, so SB follows.
                let order: &[Detector] = if self.search.classic_first && self.detector != Detector::Classic {
                    &[Detector::Classic, self.detector]
                } else {
                    &[self.detector]
                };
                for &detector in order {
                    if self.detect_in(detector, gray, roi, shrink)? {
                        self.tally.tracked += 1;
                        return Ok(Ok(()));
                    }
                }
            }
        }
        if self.may_pass_over() && self.scene.unchanged(gray)? {
            self.tally.unchanged += 1;
            return Ok(Err(Miss::Unchanged));
        }
        if self.search.budget_ms > 0.0 {
            self.credit_ms = (self.credit_ms + self.search.budget_ms).min(self.search.budget_ms * BUDGET_FRAMES);
            if self.credit_ms < self.search.budget_ms {
                self.tally.over_budget += 1;
                return Ok(Err(Miss::OverBudget));
            }
        }
        let started = std::time::Instant::now();
        let found = self.detect_in(self.detector, gray, whole, 1)?;
        self.credit_ms -= started.elapsed().as_secs_f64() * 1e3;
        self.tally.searched += 1;
        if found {
            return Ok(Ok(()));
        }
        if self.search.track {
            self.scene.remember(gray)?;
        }
        Ok(Err(Miss::NotFound))
    }

    /// `detector` on `roi` of the image (a view, not a copy), shrunk by an integer factor
    /// first if `shrink` > 1; corners in full-resolution image pixels.
    fn detect_in(&mut self, detector: Detector, gray: &Mat, roi: Rect, shrink: i32) -> Result<bool, String> {
        let view = Mat::roi(gray, roi).map_err(cv)?;
        let contrast = self.stretch().then_some(&mut self.contrast);
        let found = if shrink > 1 {
            let size = Size::new(roi.width / shrink, roi.height / shrink);
            imgproc::resize(&view, &mut self.small, size, 0.0, 0.0, imgproc::INTER_AREA).map_err(cv)?;
            run_detector(detector, &self.board, &self.small, contrast, &mut self.corners, &mut self.tally)?
        } else {
            run_detector(detector, &self.board, &view, contrast, &mut self.corners, &mut self.tally)?
        };
        if !found || self.corners.len() != self.board.corners() {
            return Ok(false);
        }
        // A shrunk pixel k covers full pixels k·s … k·s + s - 1: its centre is at k·s + (s-1)/2.
        let s = shrink as f32;
        let offset = Point2f::new(roi.x as f32 + (s - 1.0) / 2.0, roi.y as f32 + (s - 1.0) / 2.0);
        for k in 0..self.corners.len() {
            let p = self.corners.get(k).map_err(cv)?;
            self.corners.set(k, p * s + offset).map_err(cv)?;
        }
        Ok(true)
    }

    /// The pixel box around the corners, with a square's margin for the outer squares.
    fn bounding_box(&self) -> Rect {
        let (mut x0, mut y0, mut x1, mut y1) = (f32::MAX, f32::MAX, f32::MIN, f32::MIN);
        for p in self.corners.iter() {
            (x0, y0, x1, y1) = (x0.min(p.x), y0.min(p.y), x1.max(p.x), y1.max(p.y));
        }
        let m = self.smallest_square().max(4.0) * 1.5;
        Rect::new((x0 - m) as i32, (y0 - m) as i32, (x1 - x0 + 2.0 * m) as i32, (y1 - y0 + 2.0 * m) as i32)
    }

    /// The shortest side between neighbouring corners, pixels.
    fn smallest_square(&self) -> f32 {
        let (cols, rows) = (self.board.cols as usize, self.board.rows as usize);
        let at = |i: usize, j: usize| self.corners.get(j * cols + i).unwrap_or_default();
        let mut min = f32::INFINITY;
        for j in 0..rows {
            for i in 0..cols {
                let p = at(i, j);
                if i + 1 < cols {
                    min = min.min((at(i + 1, j) - p).norm() as f32);
                }
                if j + 1 < rows {
                    min = min.min((at(i, j + 1) - p).norm() as f32);
                }
            }
        }
        min
    }
}

/// A ChArUco board's corners, as many as its markers reveal, with their lattice indices.
fn find_charuco(
    charuco: &mut Charuco,
    gray: &Mat,
    corners: &mut Vector<Point2f>,
    ids: &mut Vec<u16>,
) -> Result<Result<(), Miss>, String> {
    corners.clear();
    let n = charuco.find(gray)?;
    if n < MIN_CORNERS {
        return Ok(Err(Miss::NotFound));
    }
    for k in 0..n {
        corners.push(charuco.corners().get(k).map_err(cv)?);
        ids.push(charuco.lattice_index(k) as u16);
    }
    Ok(Ok(()))
}

fn run_detector(
    detector: Detector,
    board: &Board,
    image: &impl opencv::core::ToInputArray,
    stretched: Option<&mut LocalContrast>,
    corners: &mut Vector<Point2f>,
    tally: &mut Tally,
) -> Result<bool, String> {
    let size = Size::new(board.cols as i32, board.rows as i32);
    match detector {
        Detector::Sb => {
            if calib3d::find_chessboard_corners_sb(image, size, corners, calib3d::CALIB_CB_NORMALIZE_IMAGE)
                .map_err(cv)?
            {
                return Ok(true);
            }
            // Outdoors the equalisation is what loses the board: a glare equalised over the
            // whole view leaves its squares no contrast, and past a hard shadow edge the lit
            // black squares are darker than the shaded white ones. Stretched to its local
            // range the board is found again (BENCHMARKS.md): on field-look sessions in the
            // sun, 57 and 60 of 60 frames, where CALIB_CB_EXHAUSTIVE finds 26 and 39 at the
            // same cost (OpenCV 4.6). Only a frame the first search missed pays for this one,
            // and only where it may help (`Core::stretch`).
            let Some(contrast) = stretched else { return Ok(false) };
            tally.stretched += 1;
            calib3d::find_chessboard_corners_sb(contrast.apply(image)?, size, corners, 0).map_err(cv)
        }
        Detector::Classic => {
            // No CALIB_CB_FAST_CHECK: on noisy low-contrast frames at 1.5–3.2 m it rejects 94 %
            // of the boards the full search finds (BENCHMARKS.md).
            let flags = calib3d::CALIB_CB_ADAPTIVE_THRESH | calib3d::CALIB_CB_NORMALIZE_IMAGE;
            calib3d::find_chessboard_corners(image, size, corners, flags).map_err(cv)
        }
    }
}
