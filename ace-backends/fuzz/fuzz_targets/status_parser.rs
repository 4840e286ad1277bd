//! Fuzzes the Feetech status-packet parser: `parse_status` must never panic, must consume
//! within bounds, and the incremental `StatusParser` must find the same packets whether the
//! bytes arrive at once or in two pieces.
#![no_main]

use ace_backends::so101::protocol::{Parsed, StatusParser, parse_status, split_sync_read};
use libfuzzer_sys::fuzz_target;

fn drain(p: &mut StatusParser) -> Vec<Vec<u8>> {
    let mut out = Vec::new();
    for _ in 0..10_000 {
        match p.poll() {
            Ok(Parsed::Complete(pkt)) => out.push(pkt.encode().unwrap()),
            Ok(Parsed::NeedMore(n)) => {
                assert!(n > 0);
                break;
            }
            Err(_) => {}
        }
    }
    out
}

fuzz_target!(|data: &[u8]| {
    if let Ok((pkt, used)) = parse_status(data) {
        assert!(used <= data.len());
        assert!(used >= pkt.wire_len());
        // A parsed packet re-encodes to the bytes it came from.
        assert_eq!(pkt.encode().unwrap(), &data[used - pkt.wire_len()..used]);
    }
    let mut whole = StatusParser::new();
    whole.feed(data);
    let a = drain(&mut whole);
    let cut = data
        .first()
        .map_or(0, |&b| usize::from(b) % (data.len() + 1));
    let mut split = StatusParser::new();
    split.feed(&data[..cut]);
    let mut b = drain(&mut split);
    split.feed(&data[cut..]);
    b.extend(drain(&mut split));
    assert_eq!(a, b);
    let _ = split_sync_read(data, &[1, 2, 3, 4, 5, 6], 2);
});
