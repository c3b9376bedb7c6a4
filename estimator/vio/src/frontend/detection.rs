//! New corners: FAST-9 over the left image, handed out cell by cell of a
//! grid so that features spread over the whole image.

use kornia_image::{Image, ImageSize};
use kornia_imgproc::features::FastDetector;

use super::{FrontendError, FrontendParams};

/// FAST-9: nine contiguous ring pixels brighter or darker than the centre.
const FAST_ARC_LENGTH: usize = 9;

/// FAST plus the grid bookkeeping; owns its scratch buffers so that a frame
/// allocates nothing beyond the candidate list.
pub(super) struct GridDetector {
    fast: FastDetector,
    width: usize,
    height: usize,
    grid_cols: usize,
    grid_rows: usize,
    per_cell: usize,
    min_distance_px: f64,
    border_px: f64,
    /// Pixels closer than `min_distance_px` to a feature, row-major.
    occupied: Vec<bool>,
    /// Features per grid cell, row-major.
    cell_counts: Vec<usize>,
    /// FAST candidates per grid cell, row-major.
    buckets: Vec<Vec<Candidate>>,
}

/// A FAST corner: its response (the sum of absolute ring differences, 0..1
/// intensity scale) and pixel.
#[derive(Debug, Clone, Copy)]
struct Candidate {
    response: f32,
    row: usize,
    col: usize,
}

impl Candidate {
    /// Strongest response first; ties by row, then column.
    fn strongest_first(a: &Self, b: &Self) -> std::cmp::Ordering {
        b.response
            .total_cmp(&a.response)
            .then_with(|| (a.row, a.col).cmp(&(b.row, b.col)))
    }
}

impl GridDetector {
    /// A detector for `width x height` images.
    pub(super) fn new(
        width: u32,
        height: u32,
        params: &FrontendParams,
    ) -> Result<Self, FrontendError> {
        let (width, height) = (width as usize, height as usize);
        let grid_cols = params.grid_cols as usize;
        let grid_rows = params.grid_rows as usize;
        let cells = grid_cols * grid_rows;
        let fast = FastDetector::new(
            ImageSize { width, height },
            params.fast_threshold,
            FAST_ARC_LENGTH,
            1,
        )?;
        Ok(Self {
            fast,
            width,
            height,
            grid_cols,
            grid_rows,
            per_cell: params.max_features.div_ceil(cells),
            min_distance_px: params.min_distance_px,
            border_px: params.border_px,
            occupied: vec![false; width * height],
            cell_counts: vec![0; cells],
            buckets: vec![Vec::new(); cells],
        })
    }

    /// Whether some cell holds fewer than its share of `existing` features.
    fn needs_features(&mut self, existing: &[[f64; 2]]) -> bool {
        self.count_cells(existing);
        self.cell_counts.iter().any(|&count| count < self.per_cell)
    }

    /// New corners (`[u, v]` pixels) that top up the cells holding fewer
    /// than their share, at most `budget` of them, none within the minimum
    /// distance of `existing` or of each other.
    ///
    /// Corners are handed out in rounds: round `k` offers every cell with
    /// fewer than `k` features its strongest remaining corner, strongest
    /// cells first, so that a limited budget still reaches every textured
    /// cell. Candidates are ordered by response, then row, then column: a
    /// total order, so the result does not depend on the order FAST reports
    /// them in.
    pub(super) fn detect(
        &mut self,
        image: &Image<u8, 1>,
        existing: &[[f64; 2]],
        budget: usize,
    ) -> Vec<[f64; 2]> {
        if budget == 0 || !self.needs_features(existing) {
            return Vec::new();
        }
        let border = self.border_px.ceil() as usize;
        for bucket in &mut self.buckets {
            bucket.clear();
        }
        for ([row, col], response) in self.fast.detect_direct_u8(image, border) {
            let cell = self.cell_of([col as f64, row as f64]);
            if self.cell_counts[cell] < self.per_cell {
                self.buckets[cell].push(Candidate { response, row, col });
            }
        }
        for bucket in &mut self.buckets {
            bucket.sort_unstable_by(Candidate::strongest_first);
        }

        self.occupied.fill(false);
        for point in existing {
            self.occupy(*point);
        }
        let mut next = vec![0usize; self.buckets.len()];
        let mut offers = Vec::with_capacity(self.buckets.len());
        let mut accepted = Vec::new();
        for round in 1..=self.per_cell {
            offers.clear();
            for (cell, bucket) in self.buckets.iter().enumerate() {
                if self.cell_counts[cell] >= round {
                    continue;
                }
                // Skip corners that earlier acceptances have crowded out.
                while let Some(candidate) = bucket.get(next[cell]) {
                    if !self.occupied[candidate.row * self.width + candidate.col] {
                        offers.push((cell, *candidate));
                        break;
                    }
                    next[cell] += 1;
                }
            }
            offers.sort_unstable_by(|(_, a), (_, b)| Candidate::strongest_first(a, b));
            for (cell, candidate) in &offers {
                if accepted.len() == budget {
                    return accepted;
                }
                next[*cell] += 1;
                // An offer from a neighbouring cell accepted this round may
                // have crowded this one out; the cell offers again next
                // round.
                if self.occupied[candidate.row * self.width + candidate.col] {
                    continue;
                }
                let point = [candidate.col as f64, candidate.row as f64];
                self.cell_counts[*cell] += 1;
                self.occupy(point);
                accepted.push(point);
            }
        }
        accepted
    }

    /// Counts `points` per cell into `cell_counts`.
    fn count_cells(&mut self, points: &[[f64; 2]]) {
        self.cell_counts.fill(0);
        for point in points {
            let cell = self.cell_of(*point);
            self.cell_counts[cell] += 1;
        }
    }

    /// The row-major cell holding `point`; points outside the image go to
    /// the nearest edge cell.
    fn cell_of(&self, point: [f64; 2]) -> usize {
        let col = (point[0] * self.grid_cols as f64 / self.width as f64).floor();
        let row = (point[1] * self.grid_rows as f64 / self.height as f64).floor();
        let col = (col.max(0.0) as usize).min(self.grid_cols - 1);
        let row = (row.max(0.0) as usize).min(self.grid_rows - 1);
        row * self.grid_cols + col
    }

    /// Marks the pixels closer than the minimum distance to `point`.
    fn occupy(&mut self, point: [f64; 2]) {
        let radius = self.min_distance_px;
        let max_u = self.width as f64 - 1.0;
        let max_v = self.height as f64 - 1.0;
        let u0 = (point[0] - radius).ceil().clamp(0.0, max_u) as usize;
        let u1 = (point[0] + radius).floor().clamp(0.0, max_u) as usize;
        let v0 = (point[1] - radius).ceil().clamp(0.0, max_v) as usize;
        let v1 = (point[1] + radius).floor().clamp(0.0, max_v) as usize;
        let radius_sq = radius * radius;
        for v in v0..=v1 {
            let dv = v as f64 - point[1];
            let row = &mut self.occupied[v * self.width..(v + 1) * self.width];
            for (u, cell) in row.iter_mut().enumerate().take(u1 + 1).skip(u0) {
                let du = u as f64 - point[0];
                if du * du + dv * dv < radius_sq {
                    *cell = true;
                }
            }
        }
    }
}
