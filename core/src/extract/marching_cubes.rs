//! `marching_cubes`: the fused surface as a welded, consistently oriented triangle mesh in world
//! metres, with each vertex's colour and label taken from the nearer voxel of its edge. An export
//! path: it allocates its output and, per run of blocks, a vertex and a triangle buffer of
//! exactly the size a counting pass over the run's cubes found.
//!
//! Every cube whose lowest corner is a voxel of an allocated block is visited, including cubes
//! that reach into the +x/+y/+z neighbour blocks. A cube counts only when all eight corners have
//! weight ≥ `min_weight`; vertices sit at the linear zero crossing of their edge and are shared
//! between cubes by the edge's name (lower voxel, axis), so the output is identical however
//! blocks are scheduled. A corner whose sdf is exactly 0 counts as outside; the vertices of its
//! edges then coincide and may leave zero-area triangles, which are kept.

use super::interpolate::UNOBSERVED;
use super::mc_tables::{CORNERS, EDGES, EDGE_TABLE, TRI_TABLE};
use crate::map::{Block, BlockCoord, Voxel, VoxelIndex, VoxelMap, BLOCK_SIDE};
use alloc::vec::Vec;

/// A triangle mesh with per-vertex colour and semantic label.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Mesh {
    /// Vertex positions, world frame, metres.
    pub positions: Vec<[f32; 3]>,
    /// Vertex colours, sRGB.
    pub colours: Vec<[u8; 3]>,
    /// Vertex class ids (0 = unlabelled).
    pub labels: Vec<u8>,
    /// Vertex indices, counter-clockwise seen from free space (positive sdf).
    pub triangles: Vec<[u32; 3]>,
}

/// An edge named by its lower voxel and axis (0 = x, 1 = y, 2 = z): one vertex per name.
type EdgeKey = (VoxelIndex, u8);

/// One vertex before welding.
#[derive(Debug, Clone, Copy)]
struct Vertex {
    key: EdgeKey,
    position: [f32; 3],
    colour: [u8; 3],
    label: u8,
}

/// What the cubes of a run of blocks produced.
#[derive(Default)]
struct BlockMesh {
    vertices: Vec<Vertex>,
    triangles: Vec<[EdgeKey; 3]>,
}

/// Extracts the zero level set of `map` from cubes whose corners all have weight ≥
/// `min_weight` (values below 1 count as 1: unobserved voxels never contribute).
pub fn marching_cubes(map: &VoxelMap, min_weight: u8) -> Mesh {
    let min_weight = min_weight.max(1);
    let mut order: Vec<u32> = (0..map.block_count() as u32).collect();
    order.sort_unstable_by_key(|&i| map.block_coord(i));
    let per_run = map_runs(&order, |run| {
        let (vertices, triangles) = count_run(map, run, min_weight);
        let mut out = BlockMesh {
            vertices: Vec::with_capacity(vertices),
            triangles: Vec::with_capacity(triangles),
        };
        for &i in run {
            for_each_cube(map, map.block_coord(i), min_weight, |base, corners| {
                polygonise(map.voxel_size_m(), base, corners, &mut out)
            });
        }
        out
    });
    weld(per_run)
}

/// The vertices and triangles (before welding) the cubes of the blocks `run` emit.
fn count_run(map: &VoxelMap, run: &[u32], min_weight: u8) -> (usize, usize) {
    let (mut vertices, mut triangles) = (0, 0);
    for &i in run {
        for_each_cube(map, map.block_coord(i), min_weight, |_, corners| {
            let case = cube_case(corners);
            vertices += EDGE_TABLE[case].count_ones() as usize;
            triangles += triangle_count(case);
        });
    }
    (vertices, triangles)
}

/// Blocks per parallel task: enough that the buffers a task grows cost few allocations, few
/// enough that a map of a few hundred blocks still splits across the cores.
const BLOCKS_PER_RUN: usize = 32;

#[cfg(feature = "rayon")]
fn map_runs<F: Fn(&[u32]) -> BlockMesh + Sync>(order: &[u32], f: F) -> Vec<BlockMesh> {
    use rayon::prelude::*;
    order.par_chunks(BLOCKS_PER_RUN).map(&f).collect()
}

#[cfg(not(feature = "rayon"))]
fn map_runs<F: Fn(&[u32]) -> BlockMesh>(order: &[u32], f: F) -> Vec<BlockMesh> {
    order.chunks(BLOCKS_PER_RUN).map(f).collect()
}

/// Calls `visit` with the lowest voxel and the corners of each of the 512 cubes whose lowest
/// corner lies in block `coord` and whose corners are all observed enough, in voxel order.
fn for_each_cube(
    map: &VoxelMap,
    coord: BlockCoord,
    min_weight: u8,
    mut visit: impl FnMut(VoxelIndex, &[&Voxel; 8]),
) {
    // Block `coord + (k & 1, k >> 1 & 1, k >> 2)` for k in 0..8: the cube corners reach these.
    let mut blocks: [Option<&Block>; 8] = [None; 8];
    for (k, slot) in blocks.iter_mut().enumerate() {
        let c = [
            coord[0] + (k & 1) as i32,
            coord[1] + ((k >> 1) & 1) as i32,
            coord[2] + (k >> 2) as i32,
        ];
        *slot = map.find_block(c).map(|i| map.block(i));
    }
    let side = BLOCK_SIDE as i32;
    let origin = [coord[0] * side, coord[1] * side, coord[2] * side];
    for z in 0..side {
        for y in 0..side {
            for x in 0..side {
                if let Some(corners) = cube_corners(&blocks, [x, y, z], min_weight) {
                    visit([origin[0] + x, origin[1] + y, origin[2] + z], &corners);
                }
            }
        }
    }
}

/// The cube's eight corner voxels (classic numbering), if all are present and observed enough.
fn cube_corners<'a>(
    blocks: &[Option<&'a Block>; 8],
    local: [i32; 3],
    min_weight: u8,
) -> Option<[&'a Voxel; 8]> {
    let mut out = [&UNOBSERVED; 8];
    for (slot, offset) in out.iter_mut().zip(CORNERS) {
        let l = [
            local[0] + offset[0],
            local[1] + offset[1],
            local[2] + offset[2],
        ];
        let side = BLOCK_SIDE as i32;
        let which =
            (l[0] / side) as usize | ((l[1] / side) as usize) << 1 | ((l[2] / side) as usize) << 2;
        let block = blocks[which]?;
        let voxel = &block.voxels[Block::local_index(
            (l[0] % side) as usize,
            (l[1] % side) as usize,
            (l[2] % side) as usize,
        )];
        if voxel.weight < min_weight {
            return None;
        }
        *slot = voxel;
    }
    Some(out)
}

/// The marching-cubes case of a cube: bit k set when corner k is inside (sdf < 0).
fn cube_case(corners: &[&Voxel; 8]) -> usize {
    (0..8).fold(0usize, |c, k| c | ((corners[k].sdf() < 0.0) as usize) << k)
}

/// Triangles of case `case` (its row of `TRI_TABLE` ends at the first -1).
fn triangle_count(case: usize) -> usize {
    TRI_TABLE[case]
        .chunks_exact(3)
        .take_while(|tri| tri[0] >= 0)
        .count()
}

/// Emits the triangles of one cube with lowest voxel `base`.
fn polygonise(voxel_m: f32, base: VoxelIndex, corners: &[&Voxel; 8], out: &mut BlockMesh) {
    let sdf = corners.map(|v| v.sdf());
    let cube = cube_case(corners);
    if EDGE_TABLE[cube] == 0 {
        return;
    }
    let mut keys = [(base, 0u8); 12];
    for (e, &(a, b, axis)) in EDGES.iter().enumerate() {
        if EDGE_TABLE[cube] & (1 << e) == 0 {
            continue;
        }
        let lower = CORNERS[a];
        let v = [base[0] + lower[0], base[1] + lower[1], base[2] + lower[2]];
        let t = sdf[a] / (sdf[a] - sdf[b]);
        let mut position = v.map(|c| c as f32);
        position[axis] += t;
        let near = if t < 0.5 { corners[a] } else { corners[b] };
        keys[e] = (v, axis as u8);
        out.vertices.push(Vertex {
            key: keys[e],
            position: position.map(|c| c * voxel_m),
            colour: near.rgb,
            label: near.label,
        });
    }
    for tri in TRI_TABLE[cube].chunks_exact(3) {
        if tri[0] < 0 {
            break;
        }
        out.triangles.push([0, 1, 2].map(|k| keys[tri[k] as usize]));
    }
}

/// Joins the blocks' outputs: vertices sorted by edge name with duplicates dropped (a shared
/// edge gives bit-identical vertices from either cube), triangles in block order.
fn weld(per_run: Vec<BlockMesh>) -> Mesh {
    let mut vertices: Vec<Vertex> = per_run
        .iter()
        .flat_map(|b| b.vertices.iter().copied())
        .collect();
    vertices.sort_unstable_by_key(|v| v.key);
    vertices.dedup_by_key(|v| v.key);
    let index_of = |key: &EdgeKey| {
        vertices
            .binary_search_by_key(key, |v| v.key)
            .map(|i| i as u32)
    };
    let mut mesh = Mesh {
        triangles: Vec::with_capacity(per_run.iter().map(|b| b.triangles.len()).sum()),
        ..Mesh::default()
    };
    for block in &per_run {
        for tri in &block.triangles {
            // Every triangle key was pushed as a vertex by the same cube.
            if let (Ok(a), Ok(b), Ok(c)) = (index_of(&tri[0]), index_of(&tri[1]), index_of(&tri[2]))
            {
                mesh.triangles.push([a, b, c]);
            }
        }
    }
    mesh.positions = vertices.iter().map(|v| v.position).collect();
    mesh.colours = vertices.iter().map(|v| v.colour).collect();
    mesh.labels = vertices.iter().map(|v| v.label).collect();
    mesh
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::extract::test_scenes::{exact_map, vertex_error_m, Shape};
    use alloc::collections::BTreeMap;
    use nalgebra::Vector3;

    fn sub(a: [f32; 3], b: [f32; 3]) -> Vector3<f32> {
        Vector3::new(a[0] - b[0], a[1] - b[1], a[2] - b[2])
    }

    #[test]
    fn exact_sphere_mesh_is_closed_oriented_and_on_the_surface() {
        let centre = Vector3::new(0.013, -0.021, 0.007);
        let sphere = Shape::Sphere {
            centre,
            radius: 0.2,
        };
        let map = exact_map(&sphere, 0.02, 0.08, 0.32);
        let mesh = marching_cubes(&map, 1);
        assert!(mesh.triangles.len() > 1000, "{}", mesh.triangles.len());
        assert_eq!(mesh.positions.len(), mesh.colours.len());
        assert_eq!(mesh.positions.len(), mesh.labels.len());
        assert!(mesh.labels.iter().all(|&l| l == 7));
        assert!(mesh.colours.iter().all(|&c| c == [10, 20, 30]));
        // Closed and consistently oriented: every directed edge once, its reverse once.
        let mut directed: BTreeMap<(u32, u32), u32> = BTreeMap::new();
        for t in &mesh.triangles {
            for k in 0..3 {
                *directed.entry((t[k], t[(k + 1) % 3])).or_default() += 1;
            }
        }
        for (&(a, b), &n) in &directed {
            assert_eq!(n, 1, "edge {a}->{b} used {n} times");
            assert_eq!(directed.get(&(b, a)), Some(&1), "edge {a}->{b} has no twin");
        }
        // Euler characteristic of a sphere: V - E + F = 2.
        let (v, e, f) = (
            mesh.positions.len(),
            directed.len() / 2,
            mesh.triangles.len(),
        );
        assert_eq!(v as i64 - e as i64 + f as i64, 2);
        for t in &mesh.triangles {
            let [a, b, c] = t.map(|i| mesh.positions[i as usize]);
            let n = sub(b, a).cross(&sub(c, a));
            let out = Vector3::from(a) - centre;
            assert!(n.dot(&out) > 0.0, "triangle {t:?} faces inward");
        }
        let (max_m, _) = vertex_error_m(&mesh.positions, |p| sphere.sdf(p));
        // Linear interpolation of an exact sphere SDF: well under a millimetre at 2 cm voxels.
        assert!(max_m < 0.001, "max vertex error {max_m}");
    }

    /// The counting pass sizes each run's buffers exactly (one allocation each, no growth).
    #[test]
    fn counting_pass_predicts_every_runs_buffers_exactly() {
        let sphere = Shape::Sphere {
            centre: Vector3::new(0.013, -0.021, 0.007),
            radius: 0.3,
        };
        let map = exact_map(&sphere, 0.02, 0.08, 0.4);
        let order: Vec<u32> = (0..map.block_count() as u32).collect();
        let mut runs = 0;
        for run in order.chunks(BLOCKS_PER_RUN) {
            let (vertices, triangles) = count_run(&map, run, 1);
            let mut out = BlockMesh {
                vertices: Vec::with_capacity(vertices),
                triangles: Vec::with_capacity(triangles),
            };
            for &i in run {
                for_each_cube(&map, map.block_coord(i), 1, |base, corners| {
                    polygonise(map.voxel_size_m(), base, corners, &mut out)
                });
            }
            assert_eq!(
                (out.vertices.len(), out.triangles.len()),
                (vertices, triangles)
            );
            assert_eq!(out.vertices.capacity(), vertices, "the vertex buffer grew");
            runs += usize::from(triangles > 0);
        }
        assert!(runs > 3, "{runs} runs with triangles");
    }

    /// A plane x = 3.7 voxels across 2×2×2 blocks: one welded vertex per crossed x-edge, cubes
    /// across block borders included, colour and label from the nearer voxel (x = 4).
    #[test]
    fn plane_across_blocks_is_welded_and_takes_the_nearer_voxel() {
        let voxel_m = 0.05;
        let mut map = VoxelMap::new(&crate::config::MapConfig {
            voxel_size_m: voxel_m,
            max_blocks: 8,
        })
        .unwrap();
        for k in 0..8 {
            let c = [k & 1, (k >> 1) & 1, k >> 2];
            let index = match map.find_or_allocate(c) {
                crate::map::BlockSlot::Allocated(i) => i,
                other => panic!("{other:?}"),
            };
            for (l, v) in map.block_mut(index).voxels.iter_mut().enumerate() {
                let x = (Block::local_coords(l)[0] as i32 + 8 * c[0]) as f32;
                v.tsdf = ((0.2 * (3.7 - x)).clamp(-1.0, 1.0) * crate::map::TSDF_SCALE) as i16;
                v.weight = 3;
                v.rgb = [x as u8 * 10, 1, 2];
                v.label = x as u8 + 1;
            }
        }
        let mesh = marching_cubes(&map, 3);
        // 16 × 16 crossed edges along x, 15 × 15 cubes with two triangles each.
        assert_eq!(mesh.positions.len(), 256);
        assert_eq!(mesh.triangles.len(), 450);
        for (p, (c, l)) in mesh
            .positions
            .iter()
            .zip(mesh.colours.iter().zip(&mesh.labels))
        {
            assert!((p[0] - 3.7 * voxel_m).abs() < 1e-4, "{p:?}");
            assert_eq!((*c, *l), ([40, 1, 2], 5));
        }
        for t in &mesh.triangles {
            let [a, b, c] = t.map(|i| mesh.positions[i as usize]);
            // Free space (sdf > 0) is at smaller x: triangles face -x.
            assert!(sub(b, a).cross(&sub(c, a)).x < 0.0, "{t:?}");
        }
    }

    /// Random signs hit every ambiguous face: the mesh must still be an oriented manifold
    /// (each directed edge at most once, so no edge has more than two triangles).
    #[test]
    fn random_field_gives_an_oriented_manifold() {
        let mut map = VoxelMap::new(&crate::config::MapConfig {
            voxel_size_m: 0.01,
            max_blocks: 8,
        })
        .unwrap();
        let mut seed = 0x2545_f491_4f6c_dd1du64;
        for k in 0..8 {
            let c = [k & 1, (k >> 1) & 1, k >> 2];
            let crate::map::BlockSlot::Allocated(index) = map.find_or_allocate(c) else {
                panic!("block refused");
            };
            for v in map.block_mut(index).voxels.iter_mut() {
                seed = seed.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1);
                v.tsdf = (seed >> 48) as i16 | 1;
                v.weight = 1;
            }
        }
        let mesh = marching_cubes(&map, 1);
        assert!(mesh.triangles.len() > 5000, "{}", mesh.triangles.len());
        let mut directed: BTreeMap<(u32, u32), u32> = BTreeMap::new();
        for t in &mesh.triangles {
            for k in 0..3 {
                *directed.entry((t[k], t[(k + 1) % 3])).or_default() += 1;
            }
        }
        assert!(directed.values().all(|&n| n == 1));
    }

    #[test]
    fn min_weight_excludes_weak_cubes() {
        let sphere = Shape::Sphere {
            centre: Vector3::zeros(),
            radius: 0.2,
        };
        let map = exact_map(&sphere, 0.02, 0.08, 0.32);
        assert!(!marching_cubes(&map, 0).triangles.is_empty());
        assert_eq!(marching_cubes(&map, 0), marching_cubes(&map, 1));
        assert!(marching_cubes(&map, 2).positions.is_empty());
    }

    #[cfg(feature = "rayon")]
    #[test]
    fn one_and_two_threads_give_identical_meshes() {
        use crate::extract::test_scenes::fused_scenes;
        let map = &fused_scenes(2)[2].1;
        let run = |threads| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            pool.install(|| marching_cubes(map, 1))
        };
        let (a, b) = (run(1), run(2));
        assert!(!a.triangles.is_empty());
        let bits =
            |m: &Mesh| -> Vec<u32> { m.positions.iter().flatten().map(|c| c.to_bits()).collect() };
        assert_eq!(bits(&a), bits(&b));
        assert_eq!(a, b);
    }
}
