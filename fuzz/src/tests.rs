use super::*;
use tisa_scenes::codec;
use tisa_scenes::shard::{ShardWriter, Split};

/// Deterministic mutations of `seed`: truncations, byte flips, bytes inserted and removed, and
/// a few JSON-shaped splices (a SplitMix64 stream, so a failure names a reproducible case).
fn mutations(seed: &[u8], count: usize, salt: u64) -> Vec<Vec<u8>> {
    let mut state = salt;
    let mut next = move || {
        state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    };
    let splices: [&[u8]; 8] = [
        b"1e39",
        b"-0",
        b"null",
        b"[]",
        b"{}",
        b"\"\"",
        b"NaN",
        b"99999999999999999999",
    ];
    (0..count)
        .map(|_| {
            let mut m = seed.to_vec();
            let at = |n: u64, len: usize| (n % len.max(1) as u64) as usize;
            match next() % 5 {
                0 => m.truncate(at(next(), seed.len())),
                1 => {
                    for _ in 0..1 + next() % 4 {
                        let i = at(next(), m.len());
                        if let Some(b) = m.get_mut(i) {
                            *b ^= 1 << (next() % 8);
                        }
                    }
                }
                2 => {
                    let i = at(next(), m.len());
                    m.insert(i.min(m.len()), next() as u8);
                }
                3 => {
                    let i = at(next(), m.len());
                    if i < m.len() {
                        m.remove(i);
                    }
                }
                _ => {
                    // A value replaced by a hostile one: the bytes after a ':' up to the next ',' or '}'.
                    let colons: Vec<usize> = m
                        .iter()
                        .enumerate()
                        .filter(|(_, b)| **b == b':')
                        .map(|(i, _)| i)
                        .collect();
                    if let Some(&c) = colons.get(at(next(), colons.len())) {
                        let end = m[c + 1..]
                            .iter()
                            .position(|b| *b == b',' || *b == b'}')
                            .map_or(m.len(), |p| c + 1 + p);
                        let with = splices[at(next(), splices.len())];
                        m.splice(c + 1..end, with.iter().copied());
                    }
                }
            }
            m
        })
        .collect()
}

fn example(name: &str) -> Vec<u8> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples").join(name);
    std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

const EXAMPLES: [&str; 5] = [
    "plan_features.json",
    "plan_sampled.json",
    "plan_scene.json",
    "plan_scored.json",
    "plan_sensors.json",
];

#[test]
fn every_example_request_is_accepted_and_rendered() {
    for name in EXAMPLES {
        assert_eq!(plan_request(&example(name)), Ok(()), "{name}");
    }
}

#[test]
fn mutated_requests_are_answered_without_a_panic() {
    let mut refused = 0;
    let mut total = 0;
    for (k, name) in EXAMPLES.iter().enumerate() {
        // The sensor and feature examples are large: fewer of their mutations, as each one
        // parses the whole body again.
        let count = if name.contains("sensors") || name.contains("features") {
            40
        } else {
            150
        };
        for m in mutations(&example(name), count, k as u64) {
            total += 1;
            if let Err(message) = plan_request(&m) {
                refused += 1;
                assert!(!message.is_empty(), "{name}: a refusal without a message");
            }
        }
    }
    // Most mutations break the JSON or a value; some (a flipped bit in a digit) stay valid.
    assert!(refused > total / 4 && refused < total, "{refused} of {total} refused");
    assert!(plan_request(b"").is_err() && plan_request(&[0xff; 64]).is_err());
}

/// A shard of three generated scenes, as bytes.
fn shard_bytes() -> Vec<u8> {
    let dir = std::env::temp_dir().join(format!("tisa-fuzz-seed-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("seed.tshard");
    let mut w = ShardWriter::create(&path, Split::Val, 7, 0).unwrap();
    for seed in 0..3 {
        w.push(&tisa_scenes::generate(seed)).unwrap();
    }
    let path = w.finish().unwrap();
    let bytes = std::fs::read(&path).unwrap();
    std::fs::remove_dir_all(&dir).unwrap();
    bytes
}

#[test]
fn a_shard_reads_whole_and_its_mutations_are_refused_or_read_without_a_panic() {
    let bytes = shard_bytes();
    assert_eq!(shard_file(&bytes), Ok(3));
    let mut refused = 0;
    let all = mutations(&bytes, 300, 11);
    for m in &all {
        if let Err(message) = shard_file(m) {
            refused += 1;
            assert!(!message.is_empty());
        }
    }
    // The header, index and records are all checksummed: nearly every mutation is caught.
    assert!(refused > all.len() * 9 / 10, "{refused} of {} refused", all.len());
    for cut in [0, 10, 63, 64, 65, bytes.len() / 2, bytes.len() - 1] {
        assert!(
            shard_file(&bytes[..cut]).is_err(),
            "a shard cut at {cut} bytes was read"
        );
    }
}

#[test]
fn a_scene_record_decodes_and_its_mutations_are_answered_without_a_panic() {
    let record = codec::encode(&tisa_scenes::generate(3));
    assert_eq!(scene_record(&record), Ok(()));
    let mut refused = 0;
    let all = mutations(&record, 1000, 5);
    for m in &all {
        refused += usize::from(scene_record(m).is_err());
    }
    assert!(refused > 0, "no mutation of a record was refused");
    for cut in 0..record.len().min(64) {
        assert!(
            scene_record(&record[..cut]).is_err(),
            "a record cut at {cut} bytes decoded"
        );
    }
}
