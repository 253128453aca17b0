//! The 16-byte voxel and the 8³ block that holds 512 of them.

/// Voxels along each side of a block.
pub const BLOCK_SIDE: usize = 8;
/// Voxels in one block.
pub const VOXELS_PER_BLOCK: usize = BLOCK_SIDE * BLOCK_SIDE * BLOCK_SIDE;

/// `Voxel::flags` bit set while label fusion collects a frame's votes (cleared before it returns):
/// it keeps a voxel to one vote per frame.
pub const FLAG_LABEL_VOTED: u8 = 1 << 7;

/// Scale between the normalised SDF in [-1, 1] and its stored `i16`.
pub const TSDF_SCALE: f32 = 32767.0;

/// One voxel, 16 bytes, `#[repr(C)]` so its layout is stable for tools and future GPU paths.
///
/// All-zero bytes are a valid "never observed" voxel: the block arena is allocated zeroed, so
/// untouched pages cost no memory.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Hash)]
pub struct Voxel {
    /// Supervoxel arena slot + 1; 0 = not in any supervoxel.
    pub supervoxel: u32,
    /// Truncated signed distance normalised by the truncation, times [`TSDF_SCALE`]; positive in
    /// front of the surface (free space), negative behind it.
    pub tsdf: i16,
    /// Confidence of `label` (the max-pooling weight W of the paper, §3.2).
    pub label_confidence: i16,
    /// Number of depth samples averaged, capped by `IntegrationConfig::max_weight`; 0 = unobserved.
    pub weight: u8,
    /// Number of colour samples averaged (only samples near the surface count).
    pub colour_weight: u8,
    /// Running-average colour, sRGB 0..255.
    pub rgb: [u8; 3],
    /// Semantic class id in the dataset's id space (NYU40 for ScanNet); 0 = unlabelled.
    pub label: u8,
    /// Bit flags owned by the surface-tracking stage.
    pub flags: u8,
    /// Output label committed by the supervoxel modes (its supervoxel's prediction when it was
    /// last predicted; NYU40 id, 0 = none). Kept when the voxel later leaves its supervoxel, so
    /// an exhausted arena loses no committed label.
    pub output_label: u8,
}

const _: () = assert!(core::mem::size_of::<Voxel>() == 16);

impl Voxel {
    /// Normalised signed distance in [-1, 1].
    #[inline]
    pub fn sdf(&self) -> f32 {
        self.tsdf as f32 / TSDF_SCALE
    }

    /// True once at least one depth sample reached this voxel.
    #[inline]
    pub fn is_observed(&self) -> bool {
        self.weight > 0
    }
}

/// 8×8×8 voxels, x fastest: voxel `(x, y, z)` is at `x + 8 y + 64 z`. Deliberately not
/// over-aligned: `alloc_zeroed` then maps to `calloc`, whose pages stay untouched until used
/// (an over-aligned zeroed allocation is memset in full by the system allocator).
#[repr(C)]
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Block {
    /// The voxels, x fastest.
    pub voxels: [Voxel; VOXELS_PER_BLOCK],
}

impl Block {
    /// Linear index of local voxel `(x, y, z)`, each in `0..8`.
    #[inline]
    pub fn local_index(x: usize, y: usize, z: usize) -> usize {
        x + BLOCK_SIDE * (y + BLOCK_SIDE * z)
    }

    /// Local `(x, y, z)` of linear index `i`.
    #[inline]
    pub fn local_coords(i: usize) -> [usize; 3] {
        [
            i % BLOCK_SIDE,
            (i / BLOCK_SIDE) % BLOCK_SIDE,
            i / (BLOCK_SIDE * BLOCK_SIDE),
        ]
    }
}
