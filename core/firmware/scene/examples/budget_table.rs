//! Prints README.md's memory-budget table: `MemoryBudget::of` per component for the
//! microcontroller (the firmware example's configuration), an edge box and a desktop (the
//! defaults), the SVConv ones with the shipped weights.
//!
//! ```sh
//! cargo run -p svseg-firmware-scene --example budget_table
//! ```

use svseg_core::{Config, MemoryBudget, Mode, Model};

/// The shipped SVConv weights, read for their sizes (its network buffers) and label input.
const WEIGHTS: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../../weights/svconv-default.svw"
);

/// An edge box (a few GiB of RAM): SVConv at 2 cm with room for 16,384 blocks (128 MiB of
/// voxels, a large room's surface) and the surface, supervoxel and Bayes capacities cut to
/// match.
fn edge_box() -> Config {
    let mut c = Config::with_voxel_size(0.02);
    c.segment.mode = Mode::SvConv;
    c.map.max_blocks = 1 << 14;
    c.labels.sf_max_voxels = 1 << 19;
    c.supervoxel.max_surface_voxels = 1 << 19;
    c.supervoxel.max_supervoxels = 1 << 13;
    c
}

/// Bytes as MiB, KiB or bytes, whichever reads best.
fn size(bytes: usize) -> String {
    match bytes {
        0 => "0".into(),
        b if b >= 1 << 20 => format!("{:.2} MiB", b as f64 / (1u64 << 20) as f64),
        b if b >= 1 << 10 => format!("{:.1} KiB", b as f64 / 1024.0),
        b => format!("{b} B"),
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let weights = std::fs::read(WEIGHTS)?;
    let model = Model::from_bytes(&weights)?;
    let rows = [
        ("microcontroller", svseg_firmware_scene::config(), None),
        ("edge box", edge_box(), Some(&model)),
        ("desktop (defaults)", Config::default(), Some(&model)),
    ];
    println!(
        "| configuration | mode, voxel, blocks | map | integration | labels | supervoxel | segment | total |"
    );
    println!("| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: |");
    for (name, config, model) in rows {
        let b = MemoryBudget::of(&config, model)?;
        println!(
            "| {name} | {}, {} cm, {} | {} | {} | {} | {} | {} | **{}** |",
            config.segment.mode.name(),
            config.map.voxel_size_m * 100.0,
            config.map.max_blocks,
            size(b.map_bytes),
            size(b.integration_bytes),
            size(b.labels_bytes),
            size(b.supervoxel_bytes),
            size(b.segment_bytes),
            size(b.total_bytes()),
        );
    }
    Ok(())
}
