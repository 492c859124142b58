//! Stable anchor-id-to-slot assignment.
//!
//! Raw ranging APIs list anchors in an order that changes from call to call;
//! the denoiser needs each anchor in the same slot for the whole episode
//! (paper section 2.2). Slots are handed out first come, first served and
//! never move while their anchor is heard. A slot whose anchor has been
//! silent for [`SLOT_IDLE_NANOS`] goes to a new anchor that finds every slot
//! taken (a work zone longer than twelve cones, stray ids heard once): the
//! old anchor's cone stays in the map, the denoiser and the mapper start the
//! slot afresh. A slot whose anchor was heard in one bin only and has been
//! silent for [`TRANSIENT_IDLE_NANOS`] goes sooner: a flood of stray ids,
//! each heard once, takes the slots from one another, never for long from a
//! real cone that is ranged bin after bin.

use formats::MAX_SLOTS;

/// Which anchor owns which slot.
#[derive(Debug, Clone)]
pub struct SlotTable {
    owners: [Option<u32>; MAX_SLOTS],
    /// Sensor time each slot's anchor was last heard.
    last_heard_nanos: [u64; MAX_SLOTS],
    /// Times each slot's anchor was heard at a new sensor time (saturating).
    heard_times: [u32; MAX_SLOTS],
    capacity: usize,
    reassigned: u64,
}

impl Default for SlotTable {
    /// A table of every slot.
    fn default() -> Self {
        Self::new(MAX_SLOTS)
    }
}

/// How long an anchor may be silent before its slot can go to another: 30 s,
/// a pass of a long zone at walking speed between two cones' ranges.
pub const SLOT_IDLE_NANOS: u64 = 30_000_000_000;

/// How long an anchor heard only once may hold a slot that a new anchor
/// wants, once every slot is taken: 2 s (a real cone in range is ranged
/// several times a second).
pub const TRANSIENT_IDLE_NANOS: u64 = 2_000_000_000;

impl SlotTable {
    /// A table with `capacity` usable slots (at most [`MAX_SLOTS`]).
    pub fn new(capacity: usize) -> Self {
        Self {
            owners: [None; MAX_SLOTS],
            last_heard_nanos: [0; MAX_SLOTS],
            heard_times: [0; MAX_SLOTS],
            capacity: capacity.min(MAX_SLOTS),
            reassigned: 0,
        }
    }

    /// The slot of `anchor_id`, if it has one.
    pub fn slot_of(&self, anchor_id: u32) -> Option<usize> {
        self.owners[..self.capacity].iter().position(|o| *o == Some(anchor_id))
    }

    /// The slot of `anchor_id`, heard at `t_nanos`: its own, else the first
    /// free one, else the one silent longest if that is over
    /// [`SLOT_IDLE_NANOS`]; `None` when every slot's anchor was heard since.
    pub fn get_or_assign(&mut self, anchor_id: u32, t_nanos: u64) -> Option<usize> {
        let slot = match self.slot_of(anchor_id) {
            Some(slot) => slot,
            None => {
                let taken = &self.owners[..self.capacity];
                match taken.iter().position(Option::is_none) {
                    Some(free) => free,
                    None => {
                        let idle = |s: usize, limit: u64| t_nanos >= self.last_heard_nanos[s].saturating_add(limit);
                        let quietest = (0..self.capacity).min_by_key(|s| self.last_heard_nanos[*s])?;
                        let transient = (0..self.capacity)
                            .filter(|s| self.heard_times[*s] <= 1 && idle(*s, TRANSIENT_IDLE_NANOS))
                            .min_by_key(|s| self.last_heard_nanos[*s]);
                        let slot = if idle(quietest, SLOT_IDLE_NANOS) { Some(quietest) } else { transient };
                        let slot = slot?;
                        self.reassigned += 1;
                        self.last_heard_nanos[slot] = 0;
                        self.heard_times[slot] = 0;
                        slot
                    }
                }
            }
        };
        self.owners[slot] = Some(anchor_id);
        self.note_heard(slot, t_nanos);
        Some(slot)
    }

    fn note_heard(&mut self, slot: usize, t_nanos: u64) {
        if self.heard_times[slot] == 0 || t_nanos > self.last_heard_nanos[slot] {
            self.heard_times[slot] = self.heard_times[slot].saturating_add(1);
        }
        self.last_heard_nanos[slot] = self.last_heard_nanos[slot].max(t_nanos);
    }

    /// `anchor_id`, if it owns a slot, was heard at `t_nanos` (before a bin's
    /// new anchors are given slots, so that none takes the slot of an
    /// anchor heard in the same bin).
    pub fn heard(&mut self, anchor_id: u32, t_nanos: u64) {
        if let Some(slot) = self.slot_of(anchor_id) {
            self.note_heard(slot, t_nanos);
        }
    }

    /// Slots that went from a silent anchor to a new one.
    pub fn reassigned(&self) -> u64 {
        self.reassigned
    }

    /// Slot owners, `None` for a free slot.
    pub fn owners(&self) -> &[Option<u32>; MAX_SLOTS] {
        &self.owners
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn slots_are_stable_and_bounded() {
        let mut table = SlotTable::new(2);
        assert_eq!(table.get_or_assign(7, 0), Some(0));
        assert_eq!(table.get_or_assign(3, 0), Some(1));
        assert_eq!(table.get_or_assign(7, 1), Some(0));
        assert_eq!(table.get_or_assign(9, 2), None);
        assert_eq!(table.slot_of(3), Some(1));
        assert_eq!(table.slot_of(9), None);
    }

    #[test]
    fn a_slot_silent_long_enough_goes_to_a_new_anchor() {
        let mut table = SlotTable::new(2);
        table.get_or_assign(7, 0);
        table.get_or_assign(3, 0);
        table.heard(3, 1);
        // 7 goes on ranging; 3, heard twice, falls silent.
        table.get_or_assign(7, SLOT_IDLE_NANOS);
        assert_eq!(table.get_or_assign(9, SLOT_IDLE_NANOS), None, "3 has not been silent long enough");
        assert_eq!(table.get_or_assign(9, SLOT_IDLE_NANOS + 1), Some(1), "3's slot, the quietest");
        assert_eq!((table.slot_of(3), table.reassigned()), (None, 1));
        assert_eq!(table.get_or_assign(3, SLOT_IDLE_NANOS + 2), None, "both heard within the idle time");
    }

    #[test]
    fn an_anchor_heard_once_gives_its_slot_up_sooner_to_one_that_goes_on_ranging() {
        let ms = 1_000_000;
        let mut table = SlotTable::new(2);
        // A stray id heard once takes the last free slot; a real cone ranges on in the other.
        assert_eq!(table.get_or_assign(7, 0), Some(0));
        assert_eq!(table.get_or_assign(100, 0), Some(1));
        for k in 1..=40 {
            table.heard(7, k * 100 * ms);
        }
        assert_eq!(table.get_or_assign(8, TRANSIENT_IDLE_NANOS - 1), None, "the stray is not silent long enough");
        assert_eq!(table.get_or_assign(8, TRANSIENT_IDLE_NANOS), Some(1), "the stray's slot, not the real cone's");
        assert_eq!(table.reassigned(), 1);
        // Now 8 is heard on: another stray finds no slot to take for 30 s.
        table.heard(8, TRANSIENT_IDLE_NANOS + 100 * ms);
        assert_eq!(table.get_or_assign(101, 5 * TRANSIENT_IDLE_NANOS), None);
        assert_eq!(table.slot_of(7), Some(0));
    }
}
