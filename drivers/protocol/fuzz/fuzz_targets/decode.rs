//! Arbitrary bytes into the decoder, fed whole and in chunks: it must never
//! panic, the chunking must not change the results, and every frame it yields
//! must re-encode to bytes that decode to the same frame. The board endpoint
//! gets the same bytes, and must never drive a duty beyond full scale.
#![no_main]

use libfuzzer_sys::fuzz_target;
use rdb_protocol::{
    AdcReadings, BoardConfig, BoardEndpoint, BoardHardware, DecodeError, Decoder, Frame, Magnets,
    MAX_WIRE_LEN,
};

struct NullHardware {
    max_duty: u16,
}

impl BoardHardware for NullHardware {
    fn read_adc(&mut self) -> AdcReadings {
        AdcReadings::default()
    }
    fn set_pwm(&mut self, duty: [i16; 3]) {
        for d in duty {
            self.max_duty = self.max_duty.max(d.unsigned_abs());
        }
    }
    fn set_magnets(&mut self, _magnets: Magnets) {}
    fn uart_write(&mut self, _frame: &[u8]) -> bool {
        true
    }
}

fn check(result: Result<Frame, DecodeError>) -> Result<Frame, DecodeError> {
    if let Ok(frame) = result {
        let mut buf = [0u8; MAX_WIRE_LEN];
        let n = frame
            .encode(&mut buf)
            .expect("MAX_WIRE_LEN fits every frame");
        let mut d = Decoder::new();
        let again: Option<_> = d.feed(&buf[..n]).next();
        assert_eq!(again, Some(Ok(frame)));
    }
    result
}

fuzz_target!(|data: &[u8]| {
    // The first byte picks the chunk length; the rest is the stream.
    let Some((&chunk, stream)) = data.split_first() else {
        return;
    };
    let chunk = usize::from(chunk).max(1);

    let mut whole = Decoder::new();
    let mut chunked = Decoder::new();
    let mut a = whole.feed(stream).map(check);
    for piece in stream.chunks(chunk) {
        for r in chunked.feed(piece) {
            assert_eq!(a.next(), Some(r));
        }
    }
    assert_eq!(a.next(), None);

    let mut board = BoardEndpoint::new(NullHardware { max_duty: 0 }, BoardConfig::DEFAULT);
    for (i, piece) in stream.chunks(chunk).enumerate() {
        board.on_rx_bytes(piece);
        board.on_tick((i as u32).wrapping_mul(1000));
    }
    assert!(board.hardware().max_duty <= 10_000);
});
