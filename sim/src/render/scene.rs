//! The arena as triangles: room and obstacle faces as textured quads, their
//! atlas layout, and the per-frame dynamic boxes.
//!
//! Every quad is mapped by world metres (texel size [`Scene::texel_m`] on
//! every static surface, so texel density is uniform); its triangles wind
//! counter-clockwise seen from the side its normal points to, the side
//! that is drawn.

use bytemuck::{Pod, Zeroable};
use nalgebra::{Point3, Vector3};

use super::texture::{Atlas, CELL_ALIGN, GUTTER, SurfaceKind, paint_clothing, paint_surface};
use super::view::DynamicBox;
use crate::dynamics::arena::Arena;

/// Texel size the atlas aims for on static surfaces, m.
const TARGET_TEXEL_M: f64 = 0.01;
/// Atlas width, texels.
const ATLAS_WIDTH: u32 = 4096;
/// Largest atlas height, texels: 8 M texels in all, 100 MB as the shader's
/// packed mip chain (12 bytes per texel).
const ATLAS_MAX_HEIGHT: u32 = 2048;
/// Content of the clothing cell, texels (head to feet along the height).
const CLOTHING_SIZE: [u32; 2] = [128, 256];
/// Vertices per drawn box (6 faces, 2 triangles each).
pub(crate) const BOX_VERTICES: usize = 36;

/// One vertex as the shader reads it: world position (m), unit normal of
/// the drawn side (world frame) and atlas texture coordinates (0..1).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub(crate) struct Vertex {
    pub position: [f32; 3],
    pub normal: [f32; 3],
    pub uv: [f32; 2],
}

/// A rectangle to draw: corner `origin`, edges `u_edge` and `v_edge`
/// (their cross product along `normal`), all in one frame, m.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Quad {
    pub origin: Point3<f64>,
    pub u_edge: Vector3<f64>,
    pub v_edge: Vector3<f64>,
    pub normal: Vector3<f64>,
}

impl Quad {
    fn corners(&self) -> [Point3<f64>; 4] {
        let o = self.origin;
        [
            o,
            o + self.u_edge,
            o + self.u_edge + self.v_edge,
            o + self.v_edge,
        ]
    }

    /// Appends the two triangles, corner `k` at texture coordinate `uv[k]`.
    fn push_triangles(&self, uv: [[f32; 2]; 4], out: &mut Vec<Vertex>) {
        let corners = self.corners();
        let normal = self.normal.map(|c| c as f32).into();
        for k in [0, 1, 2, 0, 2, 3] {
            out.push(Vertex {
                position: corners[k].coords.map(|c| c as f32).into(),
                normal,
                uv: uv[k],
            });
        }
    }
}

/// The six faces of an axis-aligned box (centre, half extents, m), drawn
/// from outside (`outward`) or from inside (a room). Face `2 a + s` is on
/// axis `a`, at the positive side for `s = 0`.
pub(crate) fn box_quads(center: Point3<f64>, half: Vector3<f64>, outward: bool) -> [Quad; 6] {
    std::array::from_fn(|face| {
        let (axis, sign) = (face / 2, if face % 2 == 0 { 1.0 } else { -1.0 });
        let (b, c) = ((axis + 1) % 3, (axis + 2) % 3);
        let mut u_edge = Vector3::zeros();
        u_edge[b] = 2.0 * half[b];
        let mut v_edge = Vector3::zeros();
        v_edge[c] = 2.0 * half[c];
        let mut normal = Vector3::zeros();
        normal[axis] = if outward { sign } else { -sign };
        if normal[axis] < 0.0 {
            std::mem::swap(&mut u_edge, &mut v_edge);
        }
        let mut face_center = center;
        face_center[axis] += sign * half[axis];
        Quad {
            origin: face_center - 0.5 * (u_edge + v_edge),
            u_edge,
            v_edge,
            normal,
        }
    })
}

/// The static scene ready for upload: triangles and the albedo atlas.
#[derive(Debug, Clone)]
pub(crate) struct Scene {
    /// Triangles of the room and obstacles.
    pub vertices: Vec<Vertex>,
    /// Albedo atlas with mips.
    pub atlas: Atlas,
    /// Texel size on static surfaces, m.
    pub texel_m: f64,
    /// Clothing content in the atlas: `[u0, v0, u1, v1]` (0..1), v0 at the
    /// head.
    pub clothing_uv: [f32; 4],
}

/// A surface waiting for its place in the atlas.
struct Pending {
    quad: Quad,
    kind: SurfaceKind,
    /// Texels along the atlas's x and y.
    content: [u32; 2],
    /// The quad's u edge runs along the atlas's y (so that every cell is
    /// at least as wide as it is tall, which packs tighter).
    transposed: bool,
}

/// A placed cell: its top-left texel and size (content plus gutters).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Cell {
    pub x: u32,
    pub y: u32,
    pub width: u32,
    pub height: u32,
}

/// Atlas cell size for content of `texels`: content plus gutters, rounded
/// up to [`CELL_ALIGN`].
fn cell_size(texels: u32) -> u32 {
    (texels + 2 * GUTTER).div_ceil(CELL_ALIGN) * CELL_ALIGN
}

/// Places cells in the atlas width by the skyline bottom-left rule: tallest
/// first, each where its top ends lowest (then leftmost) on the skyline of
/// the cells placed so far. `None` when a cell is wider than the atlas or
/// the cells overflow its height. Returns the cells in input order and the
/// height used.
pub(crate) fn pack(sizes: &[[u32; 2]]) -> Option<(Vec<Cell>, u32)> {
    let mut order: Vec<usize> = (0..sizes.len()).collect();
    order.sort_by_key(|&i| {
        (
            std::cmp::Reverse(sizes[i][1]),
            std::cmp::Reverse(sizes[i][0]),
            i,
        )
    });
    let mut cells = vec![
        Cell {
            x: 0,
            y: 0,
            width: 0,
            height: 0,
        };
        sizes.len()
    ];
    // The skyline: (x, width, top) segments covering the atlas width.
    let mut skyline: Vec<(u32, u32, u32)> = vec![(0, ATLAS_WIDTH, 0)];
    let mut used = 0;
    for i in order {
        let [width, height] = sizes[i];
        let mut best: Option<(u32, u32)> = None;
        for start in 0..skyline.len() {
            let x = skyline[start].0;
            if x + width > ATLAS_WIDTH {
                break;
            }
            let y = skyline[start..]
                .iter()
                .take_while(|s| s.0 < x + width)
                .map(|s| s.2)
                .max()
                .unwrap_or(0);
            if best.is_none_or(|(bx, by)| (y, x) < (by, bx)) {
                best = Some((x, y));
            }
        }
        let (x, y) = best?;
        cells[i] = Cell {
            x,
            y,
            width,
            height,
        };
        used = used.max(y + height);
        // Replace the skyline under [x, x + width) by the cell's top.
        let mut next: Vec<(u32, u32, u32)> = Vec::with_capacity(skyline.len() + 2);
        for &(sx, sw, sy) in &skyline {
            let end = sx + sw;
            if end <= x || sx >= x + width {
                next.push((sx, sw, sy));
                continue;
            }
            if sx < x {
                next.push((sx, x - sx, sy));
            }
            if sx <= x {
                next.push((x, width, y + height));
            }
            if end > x + width {
                next.push((x + width, end - x - width, sy));
            }
        }
        skyline = next;
    }
    (used <= ATLAS_MAX_HEIGHT).then_some((cells, used))
}

/// The arena's surfaces, near things first (they are drawn in this order,
/// and depth testing then spares shading what they hide): every obstacle
/// face that can be seen (not a bottom on the floor nor a top against the
/// ceiling), then the room's walls, ceiling and floor seen from inside.
fn surfaces(arena: &Arena) -> Vec<(Quad, SurfaceKind)> {
    const TOUCH_M: f64 = 1e-9;
    let [lx, ly, lz] = arena.spec.size_m;
    let mut out = Vec::new();
    for obstacle in &arena.obstacles {
        let center = Point3::from(obstacle.center);
        for quad in box_quads(center, obstacle.half_extents, true) {
            let z = quad.origin.z;
            let hidden =
                (quad.normal.z < 0.0 && z <= TOUCH_M) || (quad.normal.z > 0.0 && z >= lz - TOUCH_M);
            if !hidden {
                out.push((quad, SurfaceKind::Obstacle));
            }
        }
    }
    let room = box_quads(
        Point3::new(0.0, 0.0, 0.5 * lz),
        Vector3::new(0.5 * lx, 0.5 * ly, 0.5 * lz),
        false,
    );
    out.extend(room.into_iter().enumerate().map(|(face, quad)| {
        let kind = match face {
            4 => SurfaceKind::Ceiling,
            5 => SurfaceKind::Floor,
            _ => SurfaceKind::Wall,
        };
        (quad, kind)
    }));
    out
}

/// Builds the static scene of an arena with textures from `seed`. The
/// texel size is [`TARGET_TEXEL_M`] unless the surfaces do not fit a 4096
/// x 2048 atlas, when it grows by steps of 10 % until they do (about 1.8 cm
/// for a 22 x 20 x 8 m hall). `None` if the arena is degenerate (no
/// surface fits at any texel size up to 1 m).
pub(crate) fn build_scene(arena: &Arena, seed: u64) -> Option<Scene> {
    let surfaces = surfaces(arena);
    let mut texel_m = TARGET_TEXEL_M;
    let (pending, cells, used_height) = loop {
        let pending: Vec<Pending> = surfaces
            .iter()
            .map(|&(quad, kind)| {
                let along_u = (quad.u_edge.norm() / texel_m).ceil().max(1.0) as u32;
                let along_v = (quad.v_edge.norm() / texel_m).ceil().max(1.0) as u32;
                let transposed = along_v > along_u;
                Pending {
                    quad,
                    kind,
                    content: if transposed {
                        [along_v, along_u]
                    } else {
                        [along_u, along_v]
                    },
                    transposed,
                }
            })
            .collect();
        let mut sizes: Vec<[u32; 2]> = pending
            .iter()
            .map(|p| [cell_size(p.content[0]), cell_size(p.content[1])])
            .collect();
        sizes.push([cell_size(CLOTHING_SIZE[0]), cell_size(CLOTHING_SIZE[1])]);
        if let Some((cells, used)) = pack(&sizes) {
            break (pending, cells, used);
        }
        texel_m *= 1.1;
        if texel_m > 1.0 {
            return None;
        }
    };

    let height = used_height.div_ceil(CELL_ALIGN) * CELL_ALIGN;
    let mut atlas = Atlas::new(ATLAS_WIDTH, height);
    let (aw, ah) = (f64::from(ATLAS_WIDTH), f64::from(height));
    let mut vertices = Vec::with_capacity(6 * pending.len());
    for (index, (surface, cell)) in pending.iter().zip(&cells).enumerate() {
        let texels = paint_surface(
            surface.kind,
            seed,
            index as u64,
            cell.width as usize,
            cell.height as usize,
            texel_m,
        );
        atlas.blit(cell.x, cell.y, cell.width, &texels);
        let u0 = (f64::from(cell.x + GUTTER)) / aw;
        let v0 = (f64::from(cell.y + GUTTER)) / ah;
        let (along_u, along_v) = (
            surface.quad.u_edge.norm() / texel_m,
            surface.quad.v_edge.norm() / texel_m,
        );
        let uv = if surface.transposed {
            let (u1, v1) = (u0 + along_v / aw, v0 + along_u / ah);
            [[u0, v0], [u0, v1], [u1, v1], [u1, v0]]
        } else {
            let (u1, v1) = (u0 + along_u / aw, v0 + along_v / ah);
            [[u0, v0], [u1, v0], [u1, v1], [u0, v1]]
        }
        .map(|c| c.map(|x| x as f32));
        surface.quad.push_triangles(uv, &mut vertices);
    }

    let clothing_cell = cells[pending.len()];
    let texels = paint_clothing(
        seed,
        clothing_cell.width as usize,
        clothing_cell.height as usize,
    );
    atlas.blit(
        clothing_cell.x,
        clothing_cell.y,
        clothing_cell.width,
        &texels,
    );
    let margin = (clothing_cell.width - CLOTHING_SIZE[0]) / 2;
    let margin_y = (clothing_cell.height - CLOTHING_SIZE[1]) / 2;
    let clothing_uv = [
        f64::from(clothing_cell.x + margin) / aw,
        f64::from(clothing_cell.y + margin_y) / ah,
        f64::from(clothing_cell.x + margin + CLOTHING_SIZE[0]) / aw,
        f64::from(clothing_cell.y + margin_y + CLOTHING_SIZE[1]) / ah,
    ]
    .map(|x| x as f32);
    atlas.build_mips();
    Some(Scene {
        vertices,
        atlas,
        texel_m,
        clothing_uv,
    })
}

/// Appends the triangles of a dynamic box, in the world frame, its faces
/// mapped onto the clothing cell `clothing_uv` (see [`Scene::clothing_uv`]):
/// on the sides, texture rows follow box z from top (head) to bottom.
pub(crate) fn push_dynamic_box(dynamic: &DynamicBox, clothing_uv: [f32; 4], out: &mut Vec<Vertex>) {
    let half = Vector3::from(dynamic.half_extents_m);
    let [u0, v0, u1, v1] = clothing_uv;
    for quad in box_quads(Point3::origin(), half, true) {
        let axis = quad.normal.iamax();
        let uv = quad.corners().map(|p| {
            let fraction = |k: usize| {
                if half[k] > 0.0 {
                    0.5 + 0.5 * p[k] / half[k]
                } else {
                    0.5
                }
            };
            let (s, t) = match axis {
                0 => (fraction(1), 1.0 - fraction(2)),
                1 => (fraction(0), 1.0 - fraction(2)),
                _ => (fraction(0), fraction(1)),
            };
            [u0 + (u1 - u0) * s as f32, v0 + (v1 - v0) * t as f32]
        });
        let world = Quad {
            origin: dynamic.world_from_box * quad.origin,
            u_edge: dynamic.world_from_box * quad.u_edge,
            v_edge: dynamic.world_from_box * quad.v_edge,
            normal: dynamic.world_from_box * quad.normal,
        };
        world.push_triangles(uv, out);
    }
}
