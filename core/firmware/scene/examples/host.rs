//! The firmware example's workload on the host, in a 2-thread rayon pool with the SIMD kernels
//! the CPU has: prints the summary line the firmware prints over semihosting (the test `host`
//! compares the two), and the engine's memory budget.

use svseg_core::{Engine, MemoryBudget, StdClock};
use svseg_firmware_scene::{config, run, BudgetLine, Images};

fn main() -> Result<(), svseg_core::Error> {
    let budget = MemoryBudget::of(&config(), None)?;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .expect("a 2-thread pool");
    let summary = pool.install(|| {
        let mut engine = Engine::new(config(), None, StdClock::default())?;
        run(&mut engine, &mut Images::new())
    })?;
    println!("{summary}");
    println!("{}", BudgetLine(budget));
    Ok(())
}
