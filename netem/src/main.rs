//! `netem`: see the library docs (`cargo doc -p netem`) or `netem --help`.

use clap::Parser;

fn main() -> anyhow::Result<()> {
    process::init_logging();
    let args = netem::Args::parse();
    if let Some(netem::Command::TraceGen(g)) = &args.command {
        netem::mahimahi::write_generated(&g.spec(), g.out.as_deref())?;
        return Ok(());
    }
    let config = args.to_config()?;
    if args.check {
        println!("{config:#?}");
        return Ok(());
    }
    netem::run(config)?;
    Ok(())
}
