//! `Sender`: the control thread's send allocates nothing and waits for
//! nothing, yet every message reaches a subscriber over real Zenoh sessions
//! on loopback, in order, and dropping the sender still sends what it holds.
#![cfg(feature = "zenoh")]

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use teleop_link::site_clock::SiteClock;
use teleop_link::transport::{
    free_port, open, ReceivePath, Receiver, Sender, SessionSettings, MAX_PAYLOAD,
};
use teleop_link::wire::Reject;

/// What a subscriber saw: messages, messages out of order, the last sequence number.
#[derive(Default)]
struct Seen {
    count: AtomicU64,
    out_of_order: AtomicU64,
    last: AtomicU64,
}

/// Two peer sessions, a publisher's `Sender` on one and a subscriber on the
/// other that records each payload's leading sequence number.
fn rig(key: &str) -> (Sender, Arc<Seen>, Vec<Box<dyn std::any::Any>>) {
    let endpoint = format!("tcp/127.0.0.1:{}", free_port().unwrap());
    let a = open(&SessionSettings {
        listen: vec![endpoint.clone()],
        ..Default::default()
    })
    .unwrap();
    let b = open(&SessionSettings {
        connect: vec![endpoint],
        ..Default::default()
    })
    .unwrap();
    let seen = Arc::new(Seen::default());
    let s = seen.clone();
    let clock = SiteClock::new(Instant::now(), &Default::default());
    let rx = Receiver::<u8>::new(
        &b,
        key,
        ReceivePath::new(Default::default(), clock),
        move |p| {
            let seq = u64::from_le_bytes(p[..8].try_into().unwrap());
            if seq <= s.last.swap(seq, Ordering::SeqCst) {
                s.out_of_order.fetch_add(1, Ordering::SeqCst);
            }
            s.count.fetch_add(1, Ordering::SeqCst);
            Err(Reject::Length) // seen here; nothing for the mailbox
        },
    )
    .unwrap();
    let sender = Sender::new(&a, key).unwrap();
    // Let the subscription reach the publisher's session.
    std::thread::sleep(Duration::from_millis(500));
    (sender, seen, vec![Box::new(rx), Box::new(b), Box::new(a)])
}

fn message(seq: u64) -> [u8; 272] {
    let mut m = [7u8; 272];
    m[..8].copy_from_slice(&seq.to_le_bytes());
    m
}

fn wait_for(seen: &Seen, count: u64) {
    let start = Instant::now();
    while seen.count.load(Ordering::SeqCst) < count && start.elapsed() < Duration::from_secs(10) {
        std::thread::sleep(Duration::from_millis(10));
    }
}

#[test]
fn sending_allocates_nothing_and_every_message_arrives_in_order() {
    let (sender, seen, _keep) = rig("test/sender/order");
    for seq in 1..=100 {
        sender.send(&message(seq));
        std::thread::sleep(Duration::from_micros(200));
    }
    // One message a 200 µs: faster than the sites' 1 kHz. Zenoh's put
    // allocated eight times a message on this thread before it had its own.
    let info = allocation_counter::measure(|| {
        for seq in 101..=1100 {
            assert!(sender.send(&message(seq)));
            std::thread::sleep(Duration::from_micros(200));
        }
    });
    assert_eq!(
        info.count_total, 0,
        "{} allocations in 1000 sends",
        info.count_total
    );
    wait_for(&seen, 1100 - sender.displaced());
    assert_eq!(
        sender.displaced(),
        0,
        "the sender's thread fell four messages behind"
    );
    assert_eq!(seen.count.load(Ordering::SeqCst), 1100);
    assert_eq!(seen.out_of_order.load(Ordering::SeqCst), 0);
    assert!(
        !sender.send(&[0u8; MAX_PAYLOAD + 1]),
        "an oversized message is refused"
    );
}

#[test]
fn dropping_the_sender_sends_what_it_holds() {
    let (sender, seen, _keep) = rig("test/sender/drop");
    // Three messages back to back, then the sender goes at once (a site
    // ending): the last one still goes out over the sessions, and none is
    // lost unless given up for a newer one. (Whether the thread had already
    // sent them is up to the scheduler; that a stopped thread drains what is
    // queued is `transport::tests::a_stopped_sender_thread_drains_its_queue_first`.)
    for seq in 1..=3 {
        sender.send(&message(seq));
    }
    let displaced = sender.displaced();
    drop(sender);
    wait_for(&seen, 3 - displaced);
    assert_eq!(seen.count.load(Ordering::SeqCst), 3 - displaced);
    assert_eq!(
        seen.last.load(Ordering::SeqCst),
        3,
        "the last message went out"
    );
}
