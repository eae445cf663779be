//! Criterion bench of the frame reader's colour conversion on seeded 640 × 480 planes.
//!
//! `cargo bench -p sflm-io --bench frame_reader` — one group, one entry per row of [`CASES`]
//! and CPU level this machine has (`scalar`, the specification, then the SIMD levels: the last
//! is what runs by default), each one frame per iteration:
//! * `y4m_<colour space>` — [`Y4mSource::next_frame`] over an endless in-memory stream of the
//!   same frame: the `FRAME` line, the planes' copy out of the input buffer, the search of the
//!   planes for a `FRAME` marker and the conversion to packed RGB;
//! * `yuyv` — [`yuyv_to_rgb`], a V4L2 camera's packed 4:2:2 frame converted the same way.

use std::io::{self, Read};

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;
use sflm_control::FrameSource;
use sflm_core::CpuLevel;
use sflm_io::v4l2::yuyv_to_rgb;
use sflm_io::{Colorspace, Y4mSource};

/// Width and height of every case, pixels (the paper's 640 × 480 stream, §4.1).
const WIDTH_PX: usize = 640;
const HEIGHT_PX: usize = 480;
/// Seed of the planes.
const SEED: u64 = 11;

/// What a case reads.
#[derive(Clone, Copy)]
enum Input {
    Y4m(Colorspace),
    Yuyv,
}

struct Case {
    name: &'static str,
    input: Input,
}

const CASES: &[Case] = &[
    Case {
        name: "y4m_444",
        input: Input::Y4m(Colorspace::C444),
    },
    Case {
        name: "y4m_422",
        input: Input::Y4m(Colorspace::C422),
    },
    Case {
        name: "y4m_420jpeg",
        input: Input::Y4m(Colorspace::C420jpeg),
    },
    Case {
        name: "y4m_mono",
        input: Input::Y4m(Colorspace::Mono),
    },
    Case {
        name: "yuyv",
        input: Input::Yuyv,
    },
];

/// `n` seeded bytes over the whole range (uniform noise: no branch of the conversion is
/// favoured, every clamp is taken now and then).
fn noise(n: usize, rng: &mut Pcg64) -> Vec<u8> {
    (0..n).map(|_| rng.r#gen()).collect()
}

/// A Y4M stream's header, then the same frame over and over, for ever.
struct Endless {
    header: Vec<u8>,
    frame: Vec<u8>,
    /// Bytes of the header, then of the current frame, already handed out.
    at: usize,
    in_header: bool,
}

impl Endless {
    fn new(colorspace: Colorspace, rng: &mut Pcg64) -> Self {
        let header = format!(
            "YUV4MPEG2 W{WIDTH_PX} H{HEIGHT_PX} F15:1 Ip A1:1 C{}\n",
            colorspace.tag()
        );
        let mut frame = b"FRAME\n".to_vec();
        frame.extend(noise(colorspace.frame_bytes(WIDTH_PX, HEIGHT_PX), rng));
        Self {
            header: header.into_bytes(),
            frame,
            at: 0,
            in_header: true,
        }
    }
}

impl Read for Endless {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        let src = if self.in_header { &self.header } else { &self.frame };
        let n = buf.len().min(src.len() - self.at);
        buf[..n].copy_from_slice(&src[self.at..self.at + n]);
        self.at += n;
        if self.at == src.len() {
            (self.at, self.in_header) = (0, false);
        }
        Ok(n)
    }
}

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("frame_reader");
    group.throughput(Throughput::Elements((WIDTH_PX * HEIGHT_PX) as u64));
    for case in CASES {
        for cpu in CpuLevel::all_supported() {
            // The same seeded frame at every level.
            let mut rng = Pcg64::seed_from_u64(SEED);
            let id = BenchmarkId::new(case.name, cpu.as_str());
            match case.input {
                Input::Y4m(colorspace) => {
                    let stream = Endless::new(colorspace, &mut rng);
                    let mut source = Y4mSource::new(stream, case.name.to_owned()).unwrap();
                    source.set_cpu(cpu);
                    group.bench_function(id, |b| b.iter(|| source.next_frame().unwrap().unwrap().rgb[0]));
                }
                Input::Yuyv => {
                    let yuyv = noise(2 * WIDTH_PX * HEIGHT_PX, &mut rng);
                    let mut rgb = Vec::new();
                    group.bench_function(id, |b| {
                        b.iter(|| {
                            yuyv_to_rgb(&yuyv, WIDTH_PX, HEIGHT_PX, 2 * WIDTH_PX, cpu, &mut rgb).unwrap();
                            rgb[0]
                        })
                    });
                }
            }
        }
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
