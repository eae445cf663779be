//! Writes the seed corpus, `seeds DIR`: real samples of every format into `DIR/<target>/`
//! (NMEA sentences as receivers send them, gpsd reports, tiny Y4M streams, encoded valve frames,
//! `examples/sprayer.toml`, the URIs of the docs, tiny PNG and JPEG files). `scripts/fuzz`
//! runs it for a target whose corpus is empty; the fuzzer and `afl-cmin` take it from there.

use std::io::Cursor;
use std::path::{Path, PathBuf};

use sflm_io::valves::{FrameMode, ValveFrame};
use sflm_io::{Colorspace, FrameRate, Y4mWriter};

/// A sentence with its checksum and CR LF.
fn sentence(body: &str) -> String {
    let sum = body.bytes().fold(0u8, |a, b| a ^ b);
    format!("${body}*{sum:02X}\r\n")
}

fn nmea() -> Vec<(String, Vec<u8>)> {
    let bodies = [
        (
            "rmc",
            "GPRMC,100000.20,A,4448.00035,N,01018.00007,E,2.945,40.0,150622,,,A",
        ),
        (
            "rmc-classic",
            "GPRMC,123519,A,4807.038,N,01131.000,E,022.4,084.4,230394,003.1,W",
        ),
        ("rmc-void", "GPRMC,100000.20,V,,,,,,,150622,,,N"),
        (
            "rmc-south-west",
            "GNRMC,235959.99,A,3351.12345,S,15112.54321,W,0.000,359.9,311299,,,D",
        ),
        ("vtg", "GPVTG,40.0,T,,M,2.945,N,5.454,K,A"),
        ("vtg-old", "GPVTG,054.7,T,034.4,M,005.5,N,010.2,K"),
        (
            "gga",
            "GPGGA,100000.20,4448.00035,N,01018.00007,E,1,08,0.9,545.4,M,46.9,M,,",
        ),
        ("gga-nofix", "GPGGA,100000.20,,,,,0,00,99.9,,M,,M,,"),
        (
            "gsv",
            "GPGSV,3,1,11,03,03,111,00,04,15,270,00,06,01,010,00,13,06,292,00",
        ),
        (
            "proprietary",
            "PUBX,00,100000.20,4448.00035,N,01018.00007,E,545.4,G3,2.1,2.0,0.007,77.5,0.007,,0.9,1.2,0.8,8,0,0",
        ),
    ];
    let mut out: Vec<(String, Vec<u8>)> = bodies
        .iter()
        .map(|(name, body)| (name.to_string(), sentence(body).into_bytes()))
        .collect();
    // A receiver's second: GGA, RMC and VTG, then the next second's RMC cut off.
    let mut stream = String::new();
    stream += &sentence("GPGGA,100001.00,4448.00100,N,01018.00200,E,1,09,0.8,545.0,M,46.9,M,,");
    stream += &sentence("GPRMC,100001.00,A,4448.00100,N,01018.00200,E,3.010,41.0,150622,,,A");
    stream += &sentence("GPVTG,41.0,T,,M,3.010,N,5.575,K,A");
    stream += "$GPRMC,100002.00,A,4448.0";
    out.push(("stream".into(), stream.into_bytes()));
    out.push(("bad-checksum".into(), b"$GPRMC,garbage*00\r\n".to_vec()));
    out
}

fn gpsd() -> Vec<(String, Vec<u8>)> {
    let tpv = r#"{"class":"TPV","device":"/dev/pts/3","mode":3,"time":"2022-06-15T10:00:00.200Z","lat":44.8,"lon":10.3,"track":40.0,"speed":1.515}"#;
    let session = [
        r#"{"class":"VERSION","release":"3.25","rev":"3.25","proto_major":3,"proto_minor":15}"#,
        r#"{"class":"DEVICES","devices":[{"class":"DEVICE","path":"/dev/pts/3","activated":"2022-06-15T10:00:00.000Z","native":0,"bps":4800,"parity":"N","stopbits":1,"cycle":1.00}]}"#,
        r#"{"class":"WATCH","enable":true,"json":true,"nmea":false,"raw":0,"scaled":false,"timing":false,"split24":false,"pps":false}"#,
        r#"{"class":"SKY","device":"/dev/pts/3","satellites":[{"PRN":3,"el":3.0,"az":111.0,"ss":0.0,"used":false}]}"#,
        tpv,
        r#"{"class":"TPV","device":"/dev/pts/3","mode":2,"time":"2022-06-15T10:00:01.200Z","lat":44.80001,"lon":10.30002,"speed":1.7}"#,
    ]
    .join("\n")
        + "\n";
    vec![
        ("tpv".into(), format!("{tpv}\n").into_bytes()),
        ("tpv-nofix".into(), b"{\"class\":\"TPV\",\"mode\":1}\n".to_vec()),
        ("sky".into(), b"{\"class\":\"SKY\",\"satellites\":[]}\n".to_vec()),
        ("session".into(), session.into_bytes()),
        ("not-json".into(), b"{\"class\":\"TPV\",\xff\n".to_vec()),
    ]
}

fn y4m() -> Vec<(String, Vec<u8>)> {
    let mut out = Vec::new();
    for (name, cs) in [
        ("420jpeg", Colorspace::C420jpeg),
        ("422", Colorspace::C422),
        ("444", Colorspace::C444),
        ("mono", Colorspace::Mono),
    ] {
        let rate = FrameRate::new(25, 1).expect("a valid rate");
        let mut w = Y4mWriter::new(Vec::new(), "seed".into(), 8, 4, rate, cs).expect("a valid size");
        let rgb: Vec<u8> = (0..3 * 8 * 4).map(|i| (i * 7) as u8).collect();
        w.write_frame(&rgb).expect("in memory");
        w.write_frame(&[200; 3 * 8 * 4]).expect("in memory");
        out.push((format!("two-frames-{name}"), w.finish().expect("in memory")));
    }
    // Odd sizes, no rate, a frame with parameters, a cut-off frame.
    let mut odd = b"YUV4MPEG2 W5 H3 F0:0 Ip A1:1 C420mpeg2 XYSCSS=420MPEG2\nFRAME Ixyz\n".to_vec();
    odd.extend(std::iter::repeat_n(128u8, 15 + 2 * 3 * 2));
    odd.extend_from_slice(b"FRAME\n");
    odd.extend(std::iter::repeat_n(16u8, 7));
    out.push(("odd-cut".into(), odd));
    out
}

fn valves() -> Vec<(String, Vec<u8>)> {
    let mask = ValveFrame::mask(7, 6, 0b10_1101).expect("valid").encode();
    let duty = ValveFrame::duty(200, &[0, 64, 128, 255, 17]).expect("valid").encode();
    let wide = ValveFrame::from_states(255, FrameMode::Mask, &[1.0; 64])
        .expect("valid")
        .encode();
    let all = ValveFrame::from_states(1, FrameMode::Duty, &[0.5; 64])
        .expect("valid")
        .encode();
    let mut stream = vec![0x00, 0xA5, 0x00, 0xA5, 0x00, 0x40, 0x01];
    stream.extend_from_slice(&mask);
    stream.extend_from_slice(&[0x55; 9]);
    stream.extend_from_slice(&duty);
    vec![
        ("mask-6".into(), mask.to_vec()),
        ("duty-5".into(), duty.to_vec()),
        ("mask-64".into(), wide.to_vec()),
        ("duty-64".into(), all.to_vec()),
        ("stream-with-garbage".into(), stream),
    ]
}

fn sprayer(root: &Path) -> Vec<(String, Vec<u8>)> {
    let example = std::fs::read(root.join("examples/sprayer.toml")).expect("examples/sprayer.toml");
    // The same without comments, so that mutations land on keys and values.
    let bare: String = String::from_utf8_lossy(&example)
        .lines()
        .filter(|l| !l.trim_start().starts_with('#') && !l.trim().is_empty())
        .map(|l| format!("{l}\n"))
        .collect();
    vec![
        ("example".into(), example),
        ("example-bare".into(), bare.into_bytes()),
        (
            "rows-and-sources".into(),
            b"[nozzles]\ncount = 2\nrows = [[0, 120], [120, 240.5]]\n\n[speed]\nsources = [\"gpsd:127.0.0.1:2947\", \"encoder:gpiochip0:17?ticks_per_m=1000\", \"optical\"]\n\n[safety]\nfail_safe = \"hold\"\ntick_s = 0.01\n".to_vec(),
        ),
        ("canopy-band".into(), b"[row]\ncanopy = \"0.8..1.6\"\n[camera]\nportrait = \"ccw\"\nfocal_px = 500\n".to_vec()),
    ]
}

fn uris() -> Vec<(String, Vec<u8>)> {
    [
        "serial:/dev/ttyUSB0?baud=115200&mode=duty&heartbeat_ms=50",
        "udp:192.168.1.50:8888?mode=mask",
        "gpio:gpiochip0:5,6,13,19,26?active=low",
        "csv:valves.csv",
        "terminal",
        "nmea-serial:/dev/ttyUSB0?baud=4800&max_accel=3",
        "nmea-udp:0.0.0.0:10110",
        "gpsd://[::1]:2947",
        "v4l2:/dev/video0?width=640&height=480&fps=15&format=mjpg&timeout_ms=500",
        "encoder:gpiochip0:17?ticks_per_m=1000&edges=both&window=8&timeout_s=0.5&report_hz=50&debounce_us=100",
        "const:2.0",
        "csv:trajectory.csv",
        "sim",
        "optical",
    ]
    .iter()
    .enumerate()
    .map(|(i, u)| (format!("uri-{i:02}"), u.as_bytes().to_vec()))
    .collect()
}

fn image() -> Vec<(String, Vec<u8>)> {
    let encode = |img: image::DynamicImage, format| {
        let mut bytes = Vec::new();
        img.write_to(&mut Cursor::new(&mut bytes), format).expect("in memory");
        bytes
    };
    let rgb = image::RgbImage::from_fn(5, 3, |x, y| image::Rgb([(x * 50) as u8, (y * 80) as u8, 7]));
    let png = image::ImageFormat::Png;
    vec![
        ("rgb8.png".into(), encode(rgb.clone().into(), png)),
        (
            "l8.png".into(),
            encode(image::DynamicImage::ImageRgb8(rgb.clone()).into_luma8().into(), png),
        ),
        (
            "la8.png".into(),
            encode(
                image::DynamicImage::ImageRgb8(rgb.clone()).into_luma_alpha8().into(),
                png,
            ),
        ),
        (
            "rgba16.png".into(),
            encode(image::DynamicImage::ImageRgb8(rgb.clone()).into_rgba16().into(), png),
        ),
        (
            "l16.png".into(),
            encode(image::DynamicImage::ImageRgb8(rgb.clone()).into_luma16().into(), png),
        ),
        ("rgb8.jpg".into(), encode(rgb.clone().into(), image::ImageFormat::Jpeg)),
        (
            "l8.jpg".into(),
            encode(
                image::DynamicImage::ImageRgb8(rgb).into_luma8().into(),
                image::ImageFormat::Jpeg,
            ),
        ),
    ]
}

fn main() {
    let dir = PathBuf::from(std::env::args_os().nth(1).expect("usage: seeds DIR"));
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let sets = [
        ("nmea", nmea()),
        ("gpsd", gpsd()),
        ("y4m", y4m()),
        ("valves", valves()),
        ("sprayer", sprayer(&root)),
        ("uris", uris()),
        ("image", image()),
    ];
    for (target, seeds) in sets {
        let d = dir.join(target);
        std::fs::create_dir_all(&d).expect("create the corpus directory");
        for (name, bytes) in seeds {
            std::fs::write(d.join(format!("seed-{name}")), bytes).expect("write a seed");
        }
    }
}
