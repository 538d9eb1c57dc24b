//! `render --shard`: which shard of an array job this process renders — `K/N` as given, or
//! `auto` from the scheduler's environment (Slurm array jobs, Kubernetes Indexed Jobs).

use anyhow::Context as _;

/// `--shard auto`: the shard of an array job, from the scheduler's environment (`var` reads
/// it): Slurm, else a Kubernetes Indexed Job with `count` shards.
pub fn from_env(
    var: &dyn Fn(&str) -> Option<String>,
    count: Option<usize>,
) -> anyhow::Result<(usize, usize)> {
    let num = |name: &str| -> anyhow::Result<Option<usize>> {
        match var(name).filter(|v| !v.trim().is_empty()) {
            None => Ok(None),
            Some(v) => v.trim().parse::<usize>().map(Some).with_context(|| {
                format!("--shard auto: {name}=`{v}` is not a non-negative integer")
            }),
        }
    };
    let (k, n) = if let Some(id) = num("SLURM_ARRAY_TASK_ID")? {
        let min = num("SLURM_ARRAY_TASK_MIN")?.unwrap_or(0);
        let n = num("SLURM_ARRAY_TASK_COUNT")?.context(
            "--shard auto: SLURM_ARRAY_TASK_ID is set but SLURM_ARRAY_TASK_COUNT is not (is this an array job?)",
        )?;
        let k = id.checked_sub(min).with_context(|| {
            format!("--shard auto: SLURM_ARRAY_TASK_ID {id} is below SLURM_ARRAY_TASK_MIN {min}")
        })?;
        anyhow::ensure!(
            num("SLURM_ARRAY_TASK_STEP")?.unwrap_or(1) == 1,
            "--shard auto: a Slurm array with a step other than 1 (--array=A-B:S) does not number its tasks 0..N; use --array=0-{}",
            n.saturating_sub(1)
        );
        (k, n)
    } else if let Some(k) = num("JOB_COMPLETION_INDEX")? {
        let n = count.context(
            "--shard auto: JOB_COMPLETION_INDEX is set (a Kubernetes Indexed Job) but not the shard count: pass --shard-count N or set NERFPP_SHARD_COUNT (the Job's completions)",
        )?;
        (k, n)
    } else {
        anyhow::bail!(
            "--shard auto: neither Slurm (SLURM_ARRAY_TASK_ID) nor a Kubernetes Indexed Job (JOB_COMPLETION_INDEX) is in the environment; give --shard K/N"
        );
    };
    anyhow::ensure!(
        n >= 1 && k < n,
        "--shard auto: task {k} of {n}: need 0 ≤ K < N"
    );
    Ok((k, n))
}

/// `--shard K/N`.
pub fn parse(s: &str) -> anyhow::Result<(usize, usize)> {
    let (k, n) = s
        .split_once('/')
        .with_context(|| format!("--shard `{s}`: expected K/N"))?;
    let (k, n): (usize, usize) = (
        k.trim()
            .parse()
            .with_context(|| format!("--shard `{s}`: K"))?,
        n.trim()
            .parse()
            .with_context(|| format!("--shard `{s}`: N"))?,
    );
    anyhow::ensure!(n >= 1 && k < n, "--shard `{s}`: need 0 ≤ K < N");
    Ok((k, n))
}

#[cfg(test)]
mod tests {
    use super::from_env as shard_from_env;

    fn env<'a>(pairs: &'a [(&'a str, &'a str)]) -> impl Fn(&str) -> Option<String> + 'a {
        move |k| {
            pairs
                .iter()
                .find(|(n, _)| *n == k)
                .map(|(_, v)| v.to_string())
        }
    }

    #[test]
    fn shards_come_from_slurm_or_kubernetes() {
        let slurm = [
            ("SLURM_ARRAY_TASK_ID", "7"),
            ("SLURM_ARRAY_TASK_MIN", "5"),
            ("SLURM_ARRAY_TASK_COUNT", "4"),
        ];
        assert_eq!(shard_from_env(&env(&slurm), None).unwrap(), (2, 4));
        let k8s = [("JOB_COMPLETION_INDEX", "3")];
        assert_eq!(shard_from_env(&env(&k8s), Some(5)).unwrap(), (3, 5));
        let msg = |pairs: &[(&str, &str)], count| {
            format!("{:#}", shard_from_env(&env(pairs), count).unwrap_err())
        };
        assert!(msg(&k8s, None).contains("--shard-count"));
        assert!(msg(&[], None).contains("neither Slurm"));
        assert!(msg(&[("SLURM_ARRAY_TASK_ID", "1")], None).contains("SLURM_ARRAY_TASK_COUNT"));
        assert!(msg(&[("JOB_COMPLETION_INDEX", "5")], Some(5)).contains("0 ≤ K < N"));
        assert!(
            msg(&[("JOB_COMPLETION_INDEX", "x")], Some(5)).contains("not a non-negative integer")
        );
        let stepped = [
            ("SLURM_ARRAY_TASK_ID", "2"),
            ("SLURM_ARRAY_TASK_COUNT", "3"),
            ("SLURM_ARRAY_TASK_STEP", "2"),
        ];
        assert!(msg(&stepped, None).contains("step"));
    }
}
