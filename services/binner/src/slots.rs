//! Stable anchor-id-to-slot assignment.
//!
//! Raw ranging APIs list anchors in an order that changes from call to call;
//! the denoiser needs each anchor in the same slot for the whole episode
//! (paper section 2.2). Slots are handed out first come, first served and
//! never move while their anchor is heard. A slot whose anchor has been
//! silent for [`SLOT_IDLE_NANOS`] goes to a new anchor that finds every slot
//! taken (a work zone longer than twelve cones, stray ids heard once): the
//! old anchor's cone stays in the map, the denoiser and the mapper start the
//! slot afresh.

use formats::N_MAX_ANCHORS;

/// Which anchor owns which slot.
#[derive(Debug, Clone, Default)]
pub struct SlotTable {
    owners: [Option<u32>; N_MAX_ANCHORS],
    /// Sensor time each slot's anchor was last heard.
    last_heard_nanos: [u64; N_MAX_ANCHORS],
    capacity: usize,
    reassigned: u64,
}

/// How long an anchor may be silent before its slot can go to another: 30 s,
/// a pass of a long zone at walking speed between two cones' ranges.
pub const SLOT_IDLE_NANOS: u64 = 30_000_000_000;

impl SlotTable {
    /// A table with `capacity` usable slots (at most [`N_MAX_ANCHORS`]).
    pub fn new(capacity: usize) -> Self {
        Self {
            owners: [None; N_MAX_ANCHORS],
            last_heard_nanos: [0; N_MAX_ANCHORS],
            capacity: capacity.min(N_MAX_ANCHORS),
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
                        let quietest = (0..self.capacity).min_by_key(|s| self.last_heard_nanos[*s])?;
                        if t_nanos < self.last_heard_nanos[quietest].saturating_add(SLOT_IDLE_NANOS) {
                            return None;
                        }
                        self.reassigned += 1;
                        quietest
                    }
                }
            }
        };
        self.owners[slot] = Some(anchor_id);
        self.last_heard_nanos[slot] = self.last_heard_nanos[slot].max(t_nanos);
        Some(slot)
    }

    /// `anchor_id`, if it owns a slot, was heard at `t_nanos` (before a bin's
    /// new anchors are given slots, so that none takes the slot of an
    /// anchor heard in the same bin).
    pub fn heard(&mut self, anchor_id: u32, t_nanos: u64) {
        if let Some(slot) = self.slot_of(anchor_id) {
            self.last_heard_nanos[slot] = self.last_heard_nanos[slot].max(t_nanos);
        }
    }

    /// Slots that went from a silent anchor to a new one.
    pub fn reassigned(&self) -> u64 {
        self.reassigned
    }

    /// Slot owners, `None` for a free slot.
    pub fn owners(&self) -> &[Option<u32>; N_MAX_ANCHORS] {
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
        // 7 goes on ranging; 3 falls silent.
        table.get_or_assign(7, SLOT_IDLE_NANOS);
        assert_eq!(table.get_or_assign(9, SLOT_IDLE_NANOS - 1), None, "3 has not been silent long enough");
        assert_eq!(table.get_or_assign(9, SLOT_IDLE_NANOS), Some(1), "3's slot, the quietest");
        assert_eq!((table.slot_of(3), table.reassigned()), (None, 1));
        assert_eq!(table.get_or_assign(3, SLOT_IDLE_NANOS + 1), None, "both heard within the idle time");
    }
}
