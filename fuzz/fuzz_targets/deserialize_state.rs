//! Arbitrary bytes as a serialized FMU state, both as a whole blob and as a
//! payload sealed with a valid header and checksum (so the decoder and the
//! field checks behind the checksum are reached): refused or accepted,
//! never a panic; anything accepted passes the field checks and survives a
//! serialize/deserialize round trip unchanged.
#![no_main]

use dht::fmi2::state::{check, deserialize, seal, serialize};
use libfuzzer_sys::fuzz_target;

fn accepted(blob: &[u8]) {
    if let Ok(snap) = deserialize(blob) {
        check(&snap).expect("an accepted state passes its checks");
        let again =
            deserialize(&serialize(&snap).unwrap()).expect("a re-serialized state is accepted");
        assert_eq!(again, snap);
    }
}

fuzz_target!(|data: &[u8]| {
    accepted(data);
    accepted(&seal(data));
});
