//! Stable anchor-id-to-slot assignment.
//!
//! Raw ranging APIs list anchors in an order that changes from call to call;
//! the denoiser needs each anchor in the same slot for the whole episode
//! (paper section 2.2). Slots are handed out first come, first served and
//! never move.

use formats::N_MAX_ANCHORS;

/// Which anchor owns which slot.
#[derive(Debug, Clone, Default)]
pub struct SlotTable {
    owners: [Option<u32>; N_MAX_ANCHORS],
    capacity: usize,
}

impl SlotTable {
    /// A table with `capacity` usable slots (at most [`N_MAX_ANCHORS`]).
    pub fn new(capacity: usize) -> Self {
        Self { owners: [None; N_MAX_ANCHORS], capacity: capacity.min(N_MAX_ANCHORS) }
    }

    /// The slot of `anchor_id`, if it has one.
    pub fn slot_of(&self, anchor_id: u32) -> Option<usize> {
        self.owners[..self.capacity].iter().position(|o| *o == Some(anchor_id))
    }

    /// The slot of `anchor_id`, giving it the first free one if it has none;
    /// `None` when every slot is taken by other anchors.
    pub fn get_or_assign(&mut self, anchor_id: u32) -> Option<usize> {
        if let Some(slot) = self.slot_of(anchor_id) {
            return Some(slot);
        }
        let free = self.owners[..self.capacity].iter().position(Option::is_none)?;
        self.owners[free] = Some(anchor_id);
        Some(free)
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
        assert_eq!(table.get_or_assign(7), Some(0));
        assert_eq!(table.get_or_assign(3), Some(1));
        assert_eq!(table.get_or_assign(7), Some(0));
        assert_eq!(table.get_or_assign(9), None);
        assert_eq!(table.slot_of(3), Some(1));
        assert_eq!(table.slot_of(9), None);
    }
}
