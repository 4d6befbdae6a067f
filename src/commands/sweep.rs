//! `granmix sweep FILE.toml [--shard K/N | --merge]`.

use crate::cli::SweepArgs;
use crate::protocol::sweep::{self, Sweep};

pub fn execute(args: &SweepArgs) -> anyhow::Result<String> {
    let sw = Sweep::from_file(&args.file)?;
    if args.merge {
        let (out, shards, missing) = sweep::merge(&sw)?;
        let mut s = format!("merged {shards} shard files into {}\n", out.display());
        if missing > 0 {
            s += &format!("{missing} tasks are still missing: run the shards that hold them, then merge again\n");
        }
        return Ok(s);
    }
    let shard = args.shard.as_deref().map(sweep::parse_shard).transpose()?;
    let o = sweep::run(&sw, shard, true)?;
    Ok(format!(
        "{} tasks ({} already done, {} run now) in {}\n",
        o.tasks,
        o.already_done,
        o.ran,
        o.output.display()
    ))
}
