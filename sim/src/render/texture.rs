//! Procedural albedo textures, painted once on the CPU into an 8-bit atlas
//! with box-filtered mipmaps, then packed for the shader
//! ([`PackedChain`]).
//!
//! Every surface gets its own texture (nothing repeats, so a tracker cannot
//! confuse two places), deterministic from the scene seed and the surface's
//! index: multi-octave value noise, then tape lines, checker patches,
//! "posters" of random high-contrast rectangles, discs, rings and
//! triangles, and small stickers, at sizes from 1.5 cm to a metre, so FAST
//! finds corners at every distance. Shape edges are anti-aliased by 2 x 2
//! supersampling.
//!
//! Texel coordinates: `(x, y)` in texels from the cell's first texel, x
//! along the surface's u edge, y along its v edge; texel `(i, j)` covers
//! `[i, i + 1) x [j, j + 1)`.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Mip levels of the atlas: level 5 texels are 32 level-0 texels wide.
pub(crate) const MIP_LEVELS: u32 = 6;
/// Cells are placed and sized on multiples of this, so that every mip
/// level's texel lies inside one cell (no level mixes two surfaces).
pub(crate) const CELL_ALIGN: u32 = 1 << (MIP_LEVELS - 1);
/// Texels painted around each surface's content, on each side: the texture
/// continues past the surface's edge, so trilinear sampling at the edge
/// reads the same texture down to the last mip level.
pub(crate) const GUTTER: u32 = CELL_ALIGN;

/// Lowest and highest albedo painted: every lit surface has a radiance
/// above zero.
const ALBEDO_RANGE: (f64, f64) = (0.03, 0.95);

/// What a surface is, which sets its texture's style.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum SurfaceKind {
    /// Floor: darker, tape lines, floor markers and checkerboards.
    Floor,
    /// Ceiling: light, a grid of panel seams, a few fixtures.
    Ceiling,
    /// Wall: mid grey, many posters.
    Wall,
    /// Box or pillar: any shade, labels and stickers.
    Obstacle,
}

/// Densities (per m^2) and shades of one surface kind.
struct Style {
    /// Range of the base albedo.
    base: (f64, f64),
    posters_per_m2: f64,
    checkers_per_m2: f64,
    stickers_per_m2: f64,
    tapes_per_m2: f64,
    /// Spacing of a grid of dark seams (ceiling panels), m.
    panel_grid_m: Option<f64>,
}

impl SurfaceKind {
    fn style(self) -> Style {
        match self {
            Self::Floor => Style {
                base: (0.22, 0.38),
                posters_per_m2: 0.15,
                checkers_per_m2: 0.25,
                stickers_per_m2: 14.0,
                tapes_per_m2: 0.12,
                panel_grid_m: None,
            },
            Self::Ceiling => Style {
                base: (0.55, 0.7),
                posters_per_m2: 0.1,
                checkers_per_m2: 0.08,
                stickers_per_m2: 8.0,
                tapes_per_m2: 0.0,
                panel_grid_m: Some(0.6),
            },
            Self::Wall => Style {
                base: (0.4, 0.6),
                posters_per_m2: 0.45,
                checkers_per_m2: 0.15,
                stickers_per_m2: 14.0,
                tapes_per_m2: 0.03,
                panel_grid_m: None,
            },
            Self::Obstacle => Style {
                base: (0.2, 0.7),
                posters_per_m2: 0.8,
                checkers_per_m2: 0.3,
                stickers_per_m2: 16.0,
                tapes_per_m2: 0.2,
                panel_grid_m: None,
            },
        }
    }
}

/// A single-channel float image being painted, row-major.
struct Canvas {
    width: usize,
    height: usize,
    texels: Vec<f64>,
}

/// A shape in texel coordinates with its albedo; a checker has two.
enum Shape {
    /// Rectangle: centre, half sizes, rotation (cos, sin).
    Rect {
        center: [f64; 2],
        half: [f64; 2],
        rotation: [f64; 2],
        albedo: f64,
    },
    /// Disc, or a ring when `inner > 0`.
    Disc {
        center: [f64; 2],
        radius: f64,
        inner: f64,
        albedo: f64,
    },
    Triangle {
        corners: [[f64; 2]; 3],
        albedo: f64,
    },
    /// Checkerboard patch: centre, half sizes, rotation (cos, sin), cell.
    Checker {
        center: [f64; 2],
        half: [f64; 2],
        rotation: [f64; 2],
        cell: f64,
        albedo: [f64; 2],
    },
}

impl Shape {
    /// Axis-aligned bounds `[x0, y0, x1, y1]`, texels.
    fn bounds(&self) -> [f64; 4] {
        let rotated_extent = |half: [f64; 2], r: [f64; 2]| {
            [
                half[0] * r[0].abs() + half[1] * r[1].abs(),
                half[0] * r[1].abs() + half[1] * r[0].abs(),
            ]
        };
        let around =
            |c: [f64; 2], e: [f64; 2]| [c[0] - e[0], c[1] - e[1], c[0] + e[0], c[1] + e[1]];
        match self {
            Self::Rect {
                center,
                half,
                rotation,
                ..
            }
            | Self::Checker {
                center,
                half,
                rotation,
                ..
            } => around(*center, rotated_extent(*half, *rotation)),
            Self::Disc { center, radius, .. } => around(*center, [*radius, *radius]),
            Self::Triangle { corners, .. } => {
                let xs = corners.map(|p| p[0]);
                let ys = corners.map(|p| p[1]);
                let min = |v: [f64; 3]| v.into_iter().fold(f64::INFINITY, f64::min);
                let max = |v: [f64; 3]| v.into_iter().fold(f64::NEG_INFINITY, f64::max);
                [min(xs), min(ys), max(xs), max(ys)]
            }
        }
    }

    /// Albedo at a point, or `None` outside the shape.
    fn sample(&self, x: f64, y: f64) -> Option<f64> {
        let local = |center: [f64; 2], r: [f64; 2]| {
            let (dx, dy) = (x - center[0], y - center[1]);
            [r[0] * dx + r[1] * dy, -r[1] * dx + r[0] * dy]
        };
        match self {
            Self::Rect {
                center,
                half,
                rotation,
                albedo,
            } => {
                let p = local(*center, *rotation);
                (p[0].abs() <= half[0] && p[1].abs() <= half[1]).then_some(*albedo)
            }
            Self::Disc {
                center,
                radius,
                inner,
                albedo,
            } => {
                let r2 = (x - center[0]).powi(2) + (y - center[1]).powi(2);
                (r2 <= radius * radius && r2 >= inner * inner).then_some(*albedo)
            }
            Self::Triangle { corners, albedo } => {
                let edge = |a: [f64; 2], b: [f64; 2]| {
                    (b[0] - a[0]) * (y - a[1]) - (b[1] - a[1]) * (x - a[0])
                };
                let e = [
                    edge(corners[0], corners[1]),
                    edge(corners[1], corners[2]),
                    edge(corners[2], corners[0]),
                ];
                (e.iter().all(|v| *v >= 0.0) || e.iter().all(|v| *v <= 0.0)).then_some(*albedo)
            }
            Self::Checker {
                center,
                half,
                rotation,
                cell,
                albedo,
            } => {
                let p = local(*center, *rotation);
                if p[0].abs() > half[0] || p[1].abs() > half[1] {
                    return None;
                }
                let parity = ((p[0] + half[0]) / cell).floor() as i64
                    + ((p[1] + half[1]) / cell).floor() as i64;
                Some(albedo[parity.rem_euclid(2) as usize])
            }
        }
    }
}

impl Canvas {
    fn new(width: usize, height: usize, value: f64) -> Self {
        Self {
            width,
            height,
            texels: vec![value; width * height],
        }
    }

    /// Adds value noise of the given wavelength (texels) and amplitude:
    /// random lattice values every wavelength, smoothstep-interpolated.
    fn add_value_noise(
        &mut self,
        rng: &mut ChaCha8Rng,
        wavelength: f64,
        amplitude: f64,
        stretch_y: f64,
    ) {
        let (step_x, step_y) = (wavelength, wavelength * stretch_y);
        let nodes_x = (self.width as f64 / step_x).ceil() as usize + 2;
        let nodes_y = (self.height as f64 / step_y).ceil() as usize + 2;
        let lattice: Vec<f64> = (0..nodes_x * nodes_y)
            .map(|_| rng.random_range(-1.0..1.0) * amplitude)
            .collect();
        let axis = |n: usize, step: f64| -> Vec<(usize, f64)> {
            (0..n)
                .map(|i| {
                    let t = (i as f64 + 0.5) / step;
                    let cell = t.floor();
                    let f = t - cell;
                    (cell as usize, f * f * (3.0 - 2.0 * f))
                })
                .collect()
        };
        let columns = axis(self.width, step_x);
        let rows = axis(self.height, step_y);
        for (j, &(cy, fy)) in rows.iter().enumerate() {
            let row = &mut self.texels[j * self.width..(j + 1) * self.width];
            let (top, bottom) = (&lattice[cy * nodes_x..], &lattice[(cy + 1) * nodes_x..]);
            for (texel, &(cx, fx)) in row.iter_mut().zip(&columns) {
                let upper = top[cx] + (top[cx + 1] - top[cx]) * fx;
                let lower = bottom[cx] + (bottom[cx + 1] - bottom[cx]) * fx;
                *texel += upper + (lower - upper) * fy;
            }
        }
    }

    /// Paints a shape over the canvas with 2 x 2 supersampled coverage.
    fn stamp(&mut self, shape: &Shape) {
        let [x0, y0, x1, y1] = shape.bounds();
        let clamp = |v: f64, n: usize| v.max(0.0).min(n as f64) as usize;
        let (i0, i1) = (clamp(x0.floor(), self.width), clamp(x1.ceil(), self.width));
        let (j0, j1) = (
            clamp(y0.floor(), self.height),
            clamp(y1.ceil(), self.height),
        );
        for j in j0..j1 {
            for i in i0..i1 {
                let (mut covered, mut sum) = (0.0, 0.0);
                for (sx, sy) in [(0.25, 0.25), (0.75, 0.25), (0.25, 0.75), (0.75, 0.75)] {
                    if let Some(albedo) = shape.sample(i as f64 + sx, j as f64 + sy) {
                        covered += 0.25;
                        sum += 0.25 * albedo;
                    }
                }
                if covered > 0.0 {
                    let texel = &mut self.texels[j * self.width + i];
                    *texel = *texel * (1.0 - covered) + sum;
                }
            }
        }
    }

    /// Albedo clamped to [`ALBEDO_RANGE`] and quantised to 8 bits.
    fn to_u8(&self) -> Vec<u8> {
        self.texels
            .iter()
            .map(|v| (v.clamp(ALBEDO_RANGE.0, ALBEDO_RANGE.1) * 255.0).round() as u8)
            .collect()
    }
}

/// A uniformly random point of the canvas, texels.
fn random_point(rng: &mut ChaCha8Rng, canvas: &Canvas) -> [f64; 2] {
    [
        rng.random_range(0.0..canvas.width as f64),
        rng.random_range(0.0..canvas.height as f64),
    ]
}

/// A random rotation `(cos, sin)`; a third of them axis-aligned, as most
/// things on walls are.
fn random_rotation(rng: &mut ChaCha8Rng) -> [f64; 2] {
    if rng.random_range(0.0..1.0) < 1.0 / 3.0 {
        return [1.0, 0.0];
    }
    let angle: f64 = rng.random_range(0.0..std::f64::consts::TAU);
    [angle.cos(), angle.sin()]
}

/// A count with the given mean: its integer part plus one with the
/// probability of its fraction.
fn random_count(rng: &mut ChaCha8Rng, mean: f64) -> usize {
    let whole = mean.floor();
    whole as usize + usize::from(rng.random_range(0.0..1.0) < mean - whole)
}

/// An albedo far from `background`: dark on light, light on dark.
fn contrasting(rng: &mut ChaCha8Rng, background: f64) -> f64 {
    if background > 0.45 {
        rng.random_range(0.03..0.2)
    } else {
        rng.random_range(0.7..0.95)
    }
}

/// A random rectangle, disc, ring or triangle centred at `center` with a
/// size (texels) about `size`.
fn random_shape(rng: &mut ChaCha8Rng, center: [f64; 2], size: f64, albedo: f64) -> Shape {
    match rng.random_range(0..4u32) {
        0 => Shape::Rect {
            center,
            half: [
                0.5 * size * rng.random_range(0.3..1.0),
                0.5 * size * rng.random_range(0.3..1.0),
            ],
            rotation: random_rotation(rng),
            albedo,
        },
        1 => Shape::Disc {
            center,
            radius: 0.5 * size,
            inner: 0.0,
            albedo,
        },
        2 => Shape::Disc {
            center,
            radius: 0.5 * size,
            inner: 0.5 * size * rng.random_range(0.4..0.75),
            albedo,
        },
        _ => {
            let corner = |rng: &mut ChaCha8Rng| {
                let angle: f64 = rng.random_range(0.0..std::f64::consts::TAU);
                let radius = 0.5 * size * rng.random_range(0.5..1.0);
                [
                    center[0] + radius * angle.cos(),
                    center[1] + radius * angle.sin(),
                ]
            };
            Shape::Triangle {
                corners: [corner(rng), corner(rng), corner(rng)],
                albedo,
            }
        }
    }
}

/// Seed of one surface's generator from the scene seed and its index
/// (SplitMix64 finaliser, so neighbouring indices give unrelated streams).
fn surface_seed(seed: u64, index: u64) -> u64 {
    let mut z = seed ^ index.wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Paints the texture of surface `index` of the given kind on a cell of
/// `width` x `height` texels of `texel_m` metres each (content and gutter
/// alike: the texture continues past the surface's edges), 8-bit albedo.
pub(crate) fn paint_surface(
    kind: SurfaceKind,
    seed: u64,
    index: u64,
    width: usize,
    height: usize,
    texel_m: f64,
) -> Vec<u8> {
    let mut rng = ChaCha8Rng::seed_from_u64(surface_seed(seed, index));
    let style = kind.style();
    let base = rng.random_range(style.base.0..style.base.1);
    let mut canvas = Canvas::new(width, height, base);
    let metres = |m: f64| m / texel_m;
    for (wavelength_m, amplitude) in [(1.2, 0.1), (0.35, 0.07), (0.1, 0.05), (0.03, 0.04)] {
        if metres(wavelength_m) >= 2.0 {
            canvas.add_value_noise(&mut rng, metres(wavelength_m), amplitude, 1.0);
        }
    }
    let area_m2 = (width * height) as f64 * texel_m * texel_m;

    if let Some(spacing_m) = style.panel_grid_m {
        let spacing = metres(spacing_m);
        let seam = metres(0.012).max(1.0);
        let offset = [
            rng.random_range(0.0..spacing),
            rng.random_range(0.0..spacing),
        ];
        let albedo = base - 0.25;
        let (w, h) = (width as f64, height as f64);
        let mut x = offset[0];
        while x < w {
            canvas.stamp(&Shape::Rect {
                center: [x, 0.5 * h],
                half: [0.5 * seam, 0.5 * h],
                rotation: [1.0, 0.0],
                albedo,
            });
            x += spacing;
        }
        let mut y = offset[1];
        while y < h {
            canvas.stamp(&Shape::Rect {
                center: [0.5 * w, y],
                half: [0.5 * w, 0.5 * seam],
                rotation: [1.0, 0.0],
                albedo,
            });
            y += spacing;
        }
    }

    for _ in 0..random_count(&mut rng, area_m2 * style.tapes_per_m2) {
        let length = metres(rng.random_range(0.3..2.0));
        let width_texels = metres(rng.random_range(0.025..0.05));
        let albedo = if rng.random_range(0.0..1.0) < 0.5 {
            0.9
        } else {
            0.05
        };
        let rotation = if rng.random_range(0.0..1.0) < 0.5 {
            [1.0, 0.0]
        } else {
            [0.0, 1.0]
        };
        canvas.stamp(&Shape::Rect {
            center: random_point(&mut rng, &canvas),
            half: [0.5 * length, 0.5 * width_texels],
            rotation,
            albedo,
        });
    }

    for _ in 0..random_count(&mut rng, area_m2 * style.checkers_per_m2) {
        let cell = metres(rng.random_range(0.02..0.1));
        let cells = [rng.random_range(3..9u32), rng.random_range(3..9u32)];
        let dark = rng.random_range(0.03..0.12);
        let light = rng.random_range(0.75..0.95);
        canvas.stamp(&Shape::Checker {
            center: random_point(&mut rng, &canvas),
            half: [
                0.5 * cell * f64::from(cells[0]),
                0.5 * cell * f64::from(cells[1]),
            ],
            rotation: random_rotation(&mut rng),
            cell,
            albedo: [dark, light],
        });
    }

    for _ in 0..random_count(&mut rng, area_m2 * style.posters_per_m2) {
        paint_poster(&mut canvas, &mut rng, texel_m);
    }

    for _ in 0..random_count(&mut rng, area_m2 * style.stickers_per_m2) {
        let center = random_point(&mut rng, &canvas);
        let size_m = if rng.random_range(0.0..1.0) < 0.65 {
            rng.random_range(0.015..0.04)
        } else {
            rng.random_range(0.04..0.12)
        };
        let size = metres(size_m);
        let background = canvas.texels[(center[1] as usize) * width + center[0] as usize];
        let albedo = contrasting(&mut rng, background);
        canvas.stamp(&random_shape(&mut rng, center, size, albedo));
    }
    canvas.to_u8()
}

/// A poster: a light or dark rectangle 0.2 to 1.2 m on a side, covered with
/// contrasting shapes from 2 to 30 cm.
fn paint_poster(canvas: &mut Canvas, rng: &mut ChaCha8Rng, texel_m: f64) {
    let half = [
        0.5 * rng.random_range(0.2..1.2) / texel_m,
        0.5 * rng.random_range(0.2..1.2) / texel_m,
    ];
    let center = random_point(rng, canvas);
    let background = if rng.random_range(0.0..1.0) < 0.5 {
        rng.random_range(0.75..0.95)
    } else {
        rng.random_range(0.04..0.15)
    };
    let rotation = if rng.random_range(0.0..1.0) < 0.8 {
        [1.0, 0.0]
    } else {
        random_rotation(rng)
    };
    canvas.stamp(&Shape::Rect {
        center,
        half,
        rotation,
        albedo: background,
    });
    let area_m2 = 4.0 * half[0] * half[1] * texel_m * texel_m;
    let shapes = random_count(rng, area_m2 * 60.0).max(3);
    for _ in 0..shapes {
        let local = [
            rng.random_range(-0.85..0.85) * half[0],
            rng.random_range(-0.85..0.85) * half[1],
        ];
        let at = [
            center[0] + rotation[0] * local[0] - rotation[1] * local[1],
            center[1] + rotation[1] * local[0] + rotation[0] * local[1],
        ];
        let size = rng
            .random_range(0.02f64..0.3)
            .min(1.6 * half[0].min(half[1]) * texel_m)
            / texel_m;
        let albedo = if rng.random_range(0.0..1.0) < 0.8 {
            contrasting(rng, background)
        } else {
            rng.random_range(0.3..0.6)
        };
        canvas.stamp(&random_shape(rng, at, size, albedo));
    }
}

/// Paints the clothing of a walking person on a `width` x `height` cell
/// whose rows run from head (row 0) to feet: a tartan shirt with fabric
/// grain and folds above, dark trousers with seams and pockets below a
/// belt, nothing like the room's posters.
pub(crate) fn paint_clothing(seed: u64, width: usize, height: usize) -> Vec<u8> {
    let mut rng = ChaCha8Rng::seed_from_u64(surface_seed(seed, u64::MAX));
    let (w, h) = (width as f64, height as f64);
    let waist = 0.55 * h;
    let shirt = rng.random_range(0.35..0.6);
    let trousers = rng.random_range(0.08..0.16);
    let mut canvas = Canvas::new(width, height, 0.0);
    let periods = [
        rng.random_range(0.12..0.2) * w,
        rng.random_range(0.04..0.07) * w,
    ];
    let stripe = |t: f64, period: f64, duty: f64| {
        if (t / period).fract() < duty {
            1.0
        } else {
            0.0
        }
    };
    for j in 0..height {
        for i in 0..width {
            let (x, y) = (i as f64 + 0.5, j as f64 + 0.5);
            canvas.texels[j * width + i] = if y < waist {
                shirt - 0.18 * stripe(x, periods[0], 0.3) - 0.18 * stripe(y, periods[0], 0.3)
                    + 0.25 * stripe(x + 0.3 * periods[0], periods[1], 0.25)
                    + 0.25 * stripe(y + 0.3 * periods[0], periods[1], 0.25)
            } else {
                trousers
            };
        }
    }
    canvas.add_value_noise(&mut rng, 3.0, 0.03, 1.0);
    canvas.add_value_noise(&mut rng, 0.08 * w, 0.08, 4.0);
    let belt = 0.035 * h;
    canvas.stamp(&Shape::Rect {
        center: [0.5 * w, waist + 0.5 * belt],
        half: [0.5 * w, 0.5 * belt],
        rotation: [1.0, 0.0],
        albedo: 0.04,
    });
    canvas.stamp(&Shape::Rect {
        center: [rng.random_range(0.35..0.65) * w, waist + 0.5 * belt],
        half: [0.6 * belt, 0.4 * belt],
        rotation: [1.0, 0.0],
        albedo: 0.85,
    });
    for x in [0.25 * w, 0.5 * w, 0.75 * w] {
        canvas.stamp(&Shape::Rect {
            center: [x, 0.5 * (waist + h)],
            half: [0.004 * w + 0.5, 0.5 * (h - waist)],
            rotation: [1.0, 0.0],
            albedo: 0.28,
        });
    }
    for x in [0.15 * w, 0.85 * w] {
        canvas.stamp(&Shape::Rect {
            center: [x, waist + 0.1 * h],
            half: [0.07 * w, 0.04 * h],
            rotation: [1.0, 0.0],
            albedo: 0.3,
        });
    }
    for _ in 0..3 {
        let center = [
            rng.random_range(0.2..0.8) * w,
            rng.random_range(0.1..0.45) * h,
        ];
        canvas.stamp(&random_shape(&mut rng, center, 0.06 * w, 0.92));
    }
    canvas.to_u8()
}

/// An 8-bit albedo atlas with its mip chain, level 0 first.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Atlas {
    /// Width of level 0, texels (a multiple of [`CELL_ALIGN`]).
    pub width: u32,
    /// Height of level 0, texels (a multiple of [`CELL_ALIGN`]).
    pub height: u32,
    /// Texels of each level, row-major; level `k` is `width >> k` wide.
    pub levels: Vec<Vec<u8>>,
}

impl Atlas {
    /// A blank (black) atlas; `width` and `height` multiples of
    /// [`CELL_ALIGN`].
    pub(crate) fn new(width: u32, height: u32) -> Self {
        Self {
            width,
            height,
            levels: vec![vec![0; (width * height) as usize]],
        }
    }

    /// Copies a painted cell to level 0 at texel `(x, y)`.
    pub(crate) fn blit(&mut self, x: u32, y: u32, width: u32, texels: &[u8]) {
        let stride = self.width as usize;
        for (row, src) in texels.chunks_exact(width as usize).enumerate() {
            let start = (y as usize + row) * stride + x as usize;
            self.levels[0][start..start + width as usize].copy_from_slice(src);
        }
    }

    /// Builds levels 1 to [`MIP_LEVELS`] - 1 by 2 x 2 box filtering
    /// (rounded integer mean).
    pub(crate) fn build_mips(&mut self) {
        self.levels.truncate(1);
        for level in 1..MIP_LEVELS {
            let (src_w, src_h) = (
                (self.width >> (level - 1)) as usize,
                (self.height >> (level - 1)) as usize,
            );
            let (dst_w, dst_h) = (src_w / 2, src_h / 2);
            let src = &self.levels[level as usize - 1];
            let mut dst = vec![0u8; dst_w * dst_h];
            for (j, row) in dst.chunks_exact_mut(dst_w).enumerate() {
                let (top, bottom) = (&src[2 * j * src_w..], &src[(2 * j + 1) * src_w..]);
                for (i, texel) in row.iter_mut().enumerate() {
                    let sum = u32::from(top[2 * i])
                        + u32::from(top[2 * i + 1])
                        + u32::from(bottom[2 * i])
                        + u32::from(bottom[2 * i + 1]);
                    *texel = ((sum + 2) / 4) as u8;
                }
            }
            self.levels.push(dst);
        }
    }
}

/// The atlas's mip chain laid out in one image for the shader, 1.5 times
/// the atlas's width: level 0 at the left, level `k >= 1` at `(width,
/// height * (1 - 2^(1 - k)))`, each texel two u32s. For texel `(i, j)` of
/// level `k`: `x` packs level-`k` albedo at `(i, j)`, `(i + 1, j)`, `(i, j +
/// 1)`, `(i + 1, j + 1)` (clamped inside the level) as 4 x 8-bit unorm
/// (first in the low byte), and `y` the same four points' bilinear albedo
/// from level `k + 1` (level `k` itself for the last level). The shader
/// then filters trilinearly from a single load: bilinear weights on
/// `mix(x, y, lod - k)`.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct PackedChain {
    /// Width, texels (1.5 times the atlas width).
    pub width: u32,
    /// Height, texels (the atlas height).
    pub height: u32,
    /// Texels, row-major, `[x, y]` as described above.
    pub texels: Vec<[u32; 2]>,
}

impl Atlas {
    /// Origin of level `level` in the [`PackedChain`] image, texels.
    pub(crate) fn chain_origin(&self, level: u32) -> [u32; 2] {
        if level == 0 {
            [0, 0]
        } else {
            [self.width, self.height - (self.height >> (level - 1))]
        }
    }

    /// Level `level + 1` bilinearly resampled at the texel centres of
    /// level `level` (level `level` itself for the last level), 8-bit.
    /// Level-`k` texel centre `i` is at `i / 2 - 1/4` in level-`(k + 1)`
    /// texels: between `m - 1` and `m` (weights 1/4, 3/4) for `i = 2m`,
    /// between `m` and `m + 1` (3/4, 1/4) for `i = 2m + 1`; clamped inside
    /// the level.
    fn coarse_at_fine(&self, level: u32) -> Vec<u8> {
        let fine = &self.levels[level as usize];
        let Some(coarse) = self.levels.get(level as usize + 1) else {
            return fine.clone();
        };
        let (w, h) = (
            (self.width >> level) as usize,
            (self.height >> level) as usize,
        );
        let (cw, ch) = (w / 2, h / 2);
        let taps = |i: usize, n: usize| -> [(usize, u32); 2] {
            let m = i / 2;
            if i.is_multiple_of(2) {
                [(m.saturating_sub(1), 1), (m, 3)]
            } else {
                [(m, 3), ((m + 1).min(n - 1), 1)]
            }
        };
        // Horizontal pass into 4x weights, then vertical into 16x.
        let mut rows = vec![0u32; w * ch];
        for j in 0..ch {
            for i in 0..w {
                rows[j * w + i] = taps(i, cw)
                    .iter()
                    .map(|&(c, weight)| weight * u32::from(coarse[j * cw + c]))
                    .sum();
            }
        }
        let mut out = vec![0u8; w * h];
        for j in 0..h {
            let [(r0, w0), (r1, w1)] = taps(j, ch);
            for i in 0..w {
                let sum = w0 * rows[r0 * w + i] + w1 * rows[r1 * w + i];
                out[j * w + i] = ((sum + 8) / 16) as u8;
            }
        }
        out
    }

    /// Packs the mip chain (after [`Atlas::build_mips`]) for the shader.
    pub(crate) fn packed_chain(&self) -> PackedChain {
        let (width, height) = (self.width + self.width / 2, self.height);
        let mut texels = vec![[0u32; 2]; (width * height) as usize];
        for level in 0..self.levels.len() as u32 {
            let (w, h) = (
                (self.width >> level) as usize,
                (self.height >> level) as usize,
            );
            let [ox, oy] = self.chain_origin(level).map(|v| v as usize);
            let fine = &self.levels[level as usize];
            let coarse = self.coarse_at_fine(level);
            let quad = |image: &[u8], i: usize, j: usize| {
                let (right, below) = ((i + 1).min(w - 1), (j + 1).min(h - 1));
                u32::from_le_bytes([
                    image[j * w + i],
                    image[j * w + right],
                    image[below * w + i],
                    image[below * w + right],
                ])
            };
            for j in 0..h {
                let row = &mut texels[(oy + j) * width as usize + ox..][..w];
                for (i, texel) in row.iter_mut().enumerate() {
                    *texel = [quad(fine, i, j), quad(&coarse, i, j)];
                }
            }
        }
        PackedChain {
            width,
            height,
            texels,
        }
    }
}
