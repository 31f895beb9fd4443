//! Training sets larger than memory: a [`ShardStream`] holds a few region shards at a
//! time.
//!
//! [`super::dataset::TrainingPatches`] holds a whole training set: about 48 KiB a
//! 64 × 64 patch without RGB, 768 patches a scene, so ~36 MiB a scene; GraspNet-1Billion's
//! 100 training scenes of 256 views each (~150 GiB at 128 patches a view) are far beyond
//! a workstation's memory. A
//! `ShardStream` instead knows each shard's path and patch count (read once, with the
//! labels, by [`ShardStream::open`]) and, every epoch, visits the shards in an order
//! drawn from a seed, `group` shards at a time: the patches of one group are shuffled
//! together into batches while the next group is read on a background thread
//! ([`ShardStream::prefetch`]). Memory is then about two groups' patches, whatever the
//! size of the set.
//!
//! The batches mix patches of `group` shards (scenes) rather than of the whole set, so a
//! larger group is closer to the in-memory shuffle; each group's last `len % batch`
//! patches wait for another epoch, in which they fall in another group.

use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::thread::JoinHandle;

use rand::Rng;
use rand::seq::SliceRandom;

use super::dataset::{
    PatchChannels, RegionLabel, RegionParams, TrainingPatches, check_same_regions,
    read_shard_labels,
};
use crate::error::{Error, Result};

/// Region shards read from disk a group at a time (module docs).
#[derive(Clone, Debug, PartialEq)]
pub struct ShardStream {
    paths: Vec<PathBuf>,
    lens: Vec<usize>,
    params: RegionParams,
    channels: PatchChannels,
    group: usize,
}

impl ShardStream {
    /// Scans the shard files at `paths`: reads each one's labels (not its patches, which
    /// stay compressed), hands them to `each` (to refine the anchors from them, say),
    /// and checks that all shards share one patch geometry and region-focal radius.
    /// `group` shards are held at a time; `channels` are the ones read.
    ///
    /// # Errors
    /// [`Error::InvalidArgument`] for no paths, `group` 0, or shards of another geometry
    /// or radius than the first (naming the file); the errors of
    /// [`super::dataset::RegionShard::read`] for a file that is missing or corrupt.
    pub fn open(
        paths: Vec<PathBuf>,
        channels: PatchChannels,
        group: usize,
        mut each: impl FnMut(&Path, &[Vec<RegionLabel>]),
    ) -> Result<Self> {
        if paths.is_empty() {
            return Err(Error::invalid_argument(
                "paths",
                "no shard files to stream; write them with make_tognet_data",
            ));
        }
        if group == 0 {
            return Err(Error::invalid_argument(
                "group",
                "at least one shard must be held at a time",
            ));
        }
        let mut lens = Vec::with_capacity(paths.len());
        let mut first: Option<RegionParams> = None;
        for p in &paths {
            let (params, labels) = read_shard_labels(p)?;
            match &first {
                None => first = Some(params),
                Some(a) => check_same_regions(a, &params).map_err(|e| {
                    let reason = match e {
                        Error::InvalidArgument { reason, .. } => reason,
                        other => other.to_string(),
                    };
                    Error::invalid_argument(
                        "shard",
                        format!(
                            "{}: {reason}; the first shard is {}",
                            p.display(),
                            paths[0].display()
                        ),
                    )
                })?,
            }
            each(p, &labels);
            lens.push(labels.len());
        }
        let params = first.unwrap_or_default();
        Ok(Self {
            paths,
            lens,
            params,
            channels,
            group,
        })
    }

    /// Patches in all shards.
    pub fn len(&self) -> usize {
        self.lens.iter().sum()
    }

    /// True when no shard holds a patch.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The shard files, in the order given to [`ShardStream::open`].
    pub fn paths(&self) -> &[PathBuf] {
        &self.paths
    }

    /// Patches of each shard, in the order of [`ShardStream::paths`].
    pub fn shard_lens(&self) -> &[usize] {
        &self.lens
    }

    /// How the shards' regions were drawn.
    pub fn params(&self) -> &RegionParams {
        &self.params
    }

    /// The channels read.
    pub fn channels(&self) -> PatchChannels {
        self.channels
    }

    /// Shards held at a time.
    pub fn group(&self) -> usize {
        self.group
    }

    /// One epoch's groups: the shard indices in an order drawn from `rng`, cut into
    /// groups of [`ShardStream::group`] (the last one may be smaller). Every shard is in
    /// exactly one group.
    pub fn groups(&self, rng: &mut impl Rng) -> Vec<Vec<usize>> {
        let mut order: Vec<usize> = (0..self.paths.len()).collect();
        order.shuffle(rng);
        order.chunks(self.group).map(<[usize]>::to_vec).collect()
    }

    /// Patches in a group.
    pub fn group_len(&self, group: &[usize]) -> usize {
        group
            .iter()
            .map(|&i| self.lens.get(i).copied().unwrap_or(0))
            .sum()
    }

    /// The patches of the shards `group` (indices into [`ShardStream::paths`]), in that
    /// order.
    ///
    /// # Errors
    /// [`Error::InvalidArgument`] for an index past the shards, or a file that no longer
    /// holds the patches [`ShardStream::open`] counted (rewritten since); the errors of
    /// [`TrainingPatches::read`].
    pub fn load(&self, group: &[usize]) -> Result<TrainingPatches> {
        load_group(&self.paths, &self.lens, self.channels, group)
    }

    /// The `groups` in turn, each one read on a background thread while the one before
    /// it is used: an iterator of [`ShardStream::load`]'s results.
    pub fn prefetch(&self, groups: Vec<Vec<usize>>) -> Prefetch<TrainingPatches> {
        self.prefetch_with(groups, Ok)
    }

    /// As [`ShardStream::prefetch`], with `prepare` run on each group's patches on the
    /// background thread too (to encode their head targets, say), so the caller gets
    /// them ready to train on.
    pub fn prefetch_with<T, F>(&self, groups: Vec<Vec<usize>>, prepare: F) -> Prefetch<T>
    where
        T: Send + 'static,
        F: Fn(TrainingPatches) -> Result<T> + Send + Sync + 'static,
    {
        let mut p = Prefetch {
            paths: self.paths.clone().into(),
            lens: self.lens.clone().into(),
            channels: self.channels,
            prepare: Arc::new(prepare),
            groups: groups.into(),
            next: None,
        };
        p.start_next();
        p
    }
}

fn load_group(
    paths: &[PathBuf],
    lens: &[usize],
    channels: PatchChannels,
    group: &[usize],
) -> Result<TrainingPatches> {
    let mut all = TrainingPatches::default();
    for &i in group {
        let Some(path) = paths.get(i) else {
            return Err(Error::invalid_argument(
                "group",
                format!("shard index {i} is past the {} shards", paths.len()),
            ));
        };
        let shard = TrainingPatches::read(path, channels)?;
        if shard.len() != lens[i] {
            return Err(Error::invalid_argument(
                "shard",
                format!(
                    "{} holds {} patches, but {} when the stream was opened; it was rewritten \
                     during training: open the stream again",
                    path.display(),
                    shard.len(),
                    lens[i]
                ),
            ));
        }
        all.append(shard)?;
    }
    Ok(all)
}

/// What [`ShardStream::prefetch_with`] runs on each group's patches on the reading
/// thread.
type Prepare<T> = dyn Fn(TrainingPatches) -> Result<T> + Send + Sync;

/// [`ShardStream::prefetch`]'s iterator: yields each group's patches (prepared, with
/// [`ShardStream::prefetch_with`]), having read the next group on a background thread
/// meanwhile. Dropping it waits for a read in flight, so at most two groups are held.
pub struct Prefetch<T> {
    paths: Arc<[PathBuf]>,
    lens: Arc<[usize]>,
    channels: PatchChannels,
    prepare: Arc<Prepare<T>>,
    groups: VecDeque<Vec<usize>>,
    next: Option<JoinHandle<Result<T>>>,
}

impl<T: Send + 'static> Prefetch<T> {
    /// Groups not yet yielded, the one being read included.
    pub fn remaining(&self) -> usize {
        self.groups.len() + usize::from(self.next.is_some())
    }

    fn start_next(&mut self) {
        self.next = self.groups.pop_front().map(|group| {
            let (paths, lens, prepare) = (
                Arc::clone(&self.paths),
                Arc::clone(&self.lens),
                Arc::clone(&self.prepare),
            );
            let channels = self.channels;
            std::thread::spawn(move || prepare(load_group(&paths, &lens, channels, &group)?))
        });
    }
}

impl<T: Send + 'static> Iterator for Prefetch<T> {
    type Item = Result<T>;

    fn next(&mut self) -> Option<Self::Item> {
        let handle = self.next.take()?;
        self.start_next();
        Some(handle.join().unwrap_or_else(|_| {
            Err(Error::invalid_argument(
                "shard",
                "the thread reading a group of shards panicked",
            ))
        }))
    }
}

impl<T> Drop for Prefetch<T> {
    fn drop(&mut self) {
        if let Some(h) = self.next.take() {
            let _ = h.join();
        }
    }
}

impl<T> std::fmt::Debug for Prefetch<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Prefetch")
            .field("groups_left", &self.groups.len())
            .field("reading", &self.next.is_some())
            .finish_non_exhaustive()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tognet::dataset::tests::{four_pixel_shard, label};
    use crate::tognet::dataset::{PatchSource, RegionShard};
    use nalgebra::{Point3, Vector3};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// Shard `k` of `n` patches: every value is `k + i / 1000`; patch `j` comes from
    /// view `j` of scene `k` and has `j` labels of score `k`.
    fn shard(k: usize, n: usize, radius: f64) -> RegionShard {
        let mut s = four_pixel_shard(n, |_| 0.0, |i| k as f32 + i as f32 / 1000.0);
        s.params.radius = radius;
        s.valid = vec![true; n * 16];
        s.centers = vec![Point3::new(0.0, 0.0, 0.5); n];
        s.source = (0..n).map(|j| (k as u32, j as u32)).collect();
        s.labels = (0..n)
            .map(|j| vec![label(Vector3::zeros(), 0.1, 0.0, 0.0, k as f64); j])
            .collect();
        s
    }

    const LENS: [usize; 5] = [2, 3, 1, 4, 2];
    const XY: PatchChannels = PatchChannels {
        rgb: false,
        xy: true,
    };

    fn write_shards(dir: &Path) -> Vec<PathBuf> {
        LENS.iter()
            .enumerate()
            .map(|(k, &n)| {
                let p = dir.join(format!("region_{k:04}.npz"));
                shard(k, n, 0.02).write(&p).expect("write");
                p
            })
            .collect()
    }

    #[test]
    fn every_epoch_reads_every_patch_once_a_group_at_a_time() {
        let dir = tempfile::tempdir().expect("dir");
        let paths = write_shards(dir.path());
        let mut seen_labels = Vec::new();
        let stream = ShardStream::open(paths.clone(), XY, 2, |p, labels| {
            seen_labels.push((p.to_path_buf(), labels.len(), labels.concat().len()));
        })
        .expect("open");
        assert_eq!(stream.len(), 12);
        assert_eq!(stream.shard_lens(), LENS);
        // the labels of every shard were handed over: patch j has j labels
        let want: Vec<_> = paths
            .iter()
            .zip(LENS)
            .map(|(p, n)| (p.clone(), n, n * (n - 1) / 2))
            .collect();
        assert_eq!(seen_labels, want);

        let groups = stream.groups(&mut ChaCha8Rng::seed_from_u64(3));
        assert_eq!(groups.len(), 3);
        assert!(groups.iter().all(|g| !g.is_empty() && g.len() <= 2));
        let mut all: Vec<usize> = groups.concat();
        all.sort_unstable();
        assert_eq!(all, [0, 1, 2, 3, 4]);
        assert_eq!(groups, stream.groups(&mut ChaCha8Rng::seed_from_u64(3)));
        let orders: std::collections::BTreeSet<Vec<usize>> = (0..8)
            .map(|s| stream.groups(&mut ChaCha8Rng::seed_from_u64(s)).concat())
            .collect();
        assert!(orders.len() > 1, "the seed draws the shard order");

        let mut sources = Vec::new();
        let loaded: Vec<TrainingPatches> = stream
            .prefetch(groups.clone())
            .collect::<Result<_>>()
            .expect("prefetch");
        assert_eq!(loaded.len(), groups.len());
        for (group, patches) in groups.iter().zip(&loaded) {
            assert_eq!(patches.len(), stream.group_len(group));
            assert_eq!(patches.channels(), XY);
            // the group's shards in the group's order, each as read on its own
            let mut want = TrainingPatches::default();
            for &k in group {
                want.append(TrainingPatches::read(&paths[k], XY).expect("read"))
                    .expect("append");
            }
            assert_eq!(patches, &want);
            let (mut got, mut exp) = (Vec::new(), Vec::new());
            for i in 0..patches.len() {
                patches.extend_patch(i, &mut got);
                want.extend_patch(i, &mut exp);
            }
            assert_eq!(got, exp);
            sources.extend(patches.source.iter().copied());
        }
        // `prepare` runs on the reading thread; its errors reach the caller
        let lens: Vec<usize> = stream
            .prefetch_with(groups.clone(), |p| Ok(p.len()))
            .collect::<Result<_>>()
            .expect("prepared");
        let want: Vec<usize> = groups.iter().map(|g| stream.group_len(g)).collect();
        assert_eq!(lens, want);
        let mut failing = stream.prefetch_with(groups.clone(), |_| -> Result<()> {
            Err(Error::invalid_argument("prepare", "refused"))
        });
        assert_eq!(failing.remaining(), 3);
        assert!(failing.next().expect("one").is_err());
        assert_eq!(failing.remaining(), 2);
        sources.sort_unstable();
        let every: Vec<(u32, u32)> = LENS
            .iter()
            .enumerate()
            .flat_map(|(k, &n)| (0..n).map(move |j| (k as u32, j as u32)))
            .collect();
        assert_eq!(sources, every, "each patch exactly once");
    }

    #[test]
    fn bad_streams_are_typed_errors_naming_the_file() {
        let dir = tempfile::tempdir().expect("dir");
        let mut paths = write_shards(dir.path());
        let msg = |e: Error| e.to_string();
        assert!(
            msg(ShardStream::open(Vec::new(), XY, 2, |_, _| {}).expect_err("none"))
                .contains("no shard files")
        );
        assert!(
            msg(ShardStream::open(paths.clone(), XY, 0, |_, _| {}).expect_err("0"))
                .contains("at least one shard")
        );
        // a shard of another region-focal radius
        let odd = dir.path().join("region_0099.npz");
        shard(9, 2, 0.04).write(&odd).expect("write");
        paths.push(odd);
        let e = msg(ShardStream::open(paths.clone(), XY, 2, |_, _| {}).expect_err("radius"));
        assert!(
            e.contains("region_0099.npz") && e.contains("region-focal radius"),
            "{e}"
        );
        paths.pop();
        // a missing file, a corrupt one
        let gone = dir.path().join("region_0100.npz");
        let e = msg(ShardStream::open(vec![gone], XY, 2, |_, _| {}).expect_err("missing"));
        assert!(e.contains("region_0100.npz"), "{e}");
        std::fs::write(&paths[1], b"PK\x03\x04 not a zip").expect("junk");
        let e = msg(ShardStream::open(paths.clone(), XY, 2, |_, _| {}).expect_err("corrupt"));
        assert!(e.contains("region_0001.npz"), "{e}");
        // a shard rewritten after the stream was opened, an index past the shards
        shard(1, LENS[1], 0.02).write(&paths[1]).expect("write");
        let stream = ShardStream::open(paths.clone(), XY, 2, |_, _| {}).expect("open");
        shard(1, 7, 0.02).write(&paths[1]).expect("rewrite");
        let e = msg(stream.load(&[0, 1]).expect_err("rewritten"));
        assert!(
            e.contains("region_0001.npz") && e.contains("rewritten"),
            "{e}"
        );
        let e = msg(stream
            .prefetch(vec![vec![1]])
            .next()
            .expect("one")
            .expect_err("rewritten"));
        assert!(e.contains("rewritten"), "{e}");
        assert!(msg(stream.load(&[5]).expect_err("index")).contains("past the 5 shards"));
    }
}
