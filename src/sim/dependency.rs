//! The paper's physical dependency between objects: object j depends on object i when
//! removing i makes j move. It orders the scene search (supports are placed before what rests
//! on them) and classifies evaluation scenes (independent, two- and three-object dependencies).
//!
//! It is measured with the physics rather than guessed from contacts: a touching neighbour
//! that does not carry j is no dependency, and an object leaning against another depends on it
//! although it also touches the table.

use nalgebra::Isometry3;

use crate::physics::{PhysicsBody, PhysicsError, PhysicsWorld};

/// How "removing i makes j move" is tested.
#[derive(Debug, Clone, PartialEq)]
pub struct DependencyOptions {
    /// Simulated time after a removal, s. Default 0.5: an unsupported object falls 1.2 m in
    /// that time, far past the thresholds, while a supported one stays put.
    pub duration: f64,
    /// An object displaced farther than this, m, has moved. Default 0.005: half the
    /// thinnest built-in object (a 10 mm book), so that what rests on it counts as carried
    /// (it drops by that thickness when the book goes), and still well above the
    /// sub-millimetre creep of a re-simulated resting contact.
    pub max_translation: f64,
    /// An object turned by more than this, rad, has moved. Default 5°, so that a tall object
    /// losing what it leans on counts even before its centre has travelled 1 cm.
    pub max_rotation: f64,
}

impl Default for DependencyOptions {
    fn default() -> Self {
        DependencyOptions {
            duration: 0.5,
            max_translation: 0.005,
            max_rotation: 5f64.to_radians(),
        }
    }
}

/// A support list names an object that is not in the graph, or the object itself.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("object {object}: support {support} is not another of the {objects} objects")]
pub struct InvalidSupport {
    /// The object whose list is wrong.
    pub object: usize,
    /// The offending entry.
    pub support: usize,
    /// Number of objects.
    pub objects: usize,
}

/// Which objects each object depends on (indices into the configuration it was built from).
#[derive(Debug, Clone, PartialEq)]
pub struct DependencyGraph {
    /// `supports[j]`: the objects j depends on, sorted, without repeats.
    supports: Vec<Vec<usize>>,
}

impl DependencyGraph {
    /// A graph from each object's supports (`supports[j]` = the objects j depends on); the
    /// lists are sorted and deduplicated.
    pub fn from_supports(mut supports: Vec<Vec<usize>>) -> Result<Self, InvalidSupport> {
        let objects = supports.len();
        for (object, list) in supports.iter_mut().enumerate() {
            if let Some(&support) = list.iter().find(|&&i| i >= objects || i == object) {
                return Err(InvalidSupport {
                    object,
                    support,
                    objects,
                });
            }
            list.sort_unstable();
            list.dedup();
        }
        Ok(DependencyGraph { supports })
    }

    /// Measures the dependencies of a settled configuration: for each object i, simulates
    /// the others without it for `options.duration`, and j depends on i when it ends farther
    /// than the thresholds from where it ends with i present.
    ///
    /// The reference is that simulation with every object present, not the input poses, so
    /// that what a fresh simulation does to a resting pile on its own (contacts re-found
    /// without warm start, a slow creep) is not mistaken for a dependency. Removing an object
    /// makes everything it carries move, directly or through others, so `depends_on` holds
    /// indirect supports too (the top of a three-stack depends on both objects below it).
    pub fn measure(
        physics: &mut PhysicsWorld,
        objects: &[(&PhysicsBody, Isometry3<f64>)],
        options: &DependencyOptions,
    ) -> Result<Self, PhysicsError> {
        let steps = ((options.duration / physics.options().timestep).ceil() as usize).max(1);
        let reference = physics.simulate_for(objects, steps)?;
        let mut supports = vec![Vec::new(); objects.len()];
        let mut without = Vec::with_capacity(objects.len());
        for removed in 0..objects.len() {
            without.clear();
            without.extend(
                objects
                    .iter()
                    .enumerate()
                    .filter(|(k, _)| *k != removed)
                    .map(|(_, o)| *o),
            );
            let ends = physics.simulate_for(&without, steps)?;
            let others = (0..objects.len()).filter(|&k| k != removed);
            for (j, end) in others.zip(ends) {
                let (from, to) = (&reference[j], &end);
                let moved = (to.translation.vector - from.translation.vector).norm();
                let turned = from.rotation.angle_to(&to.rotation);
                if moved > options.max_translation || turned > options.max_rotation {
                    supports[j].push(removed);
                }
            }
        }
        Ok(DependencyGraph { supports })
    }

    /// Number of objects.
    pub fn len(&self) -> usize {
        self.supports.len()
    }

    /// True for a graph of no objects.
    pub fn is_empty(&self) -> bool {
        self.supports.is_empty()
    }

    /// The objects `j` depends on, sorted (empty for an index out of range).
    pub fn depends_on(&self, j: usize) -> &[usize] {
        self.supports.get(j).map_or(&[], Vec::as_slice)
    }

    /// True when no object depends on another.
    pub fn has_no_dependencies(&self) -> bool {
        self.supports.iter().all(Vec::is_empty)
    }

    /// The objects in the order they can be placed: layer 0 depends on nothing, layer k on
    /// earlier layers only, and it holds every object whose supports are all in earlier
    /// layers (longest-path layering). Objects that depend on each other (two boxes leaning
    /// against each other; a cycle in general) can only stand together, so a cycle is one
    /// unit: all its members share the layer after their outside supports. Indices in each
    /// layer are sorted.
    pub fn layers(&self) -> Vec<Vec<usize>> {
        let n = self.len();
        // reach[j][i]: j depends on i directly or through others (transitive closure).
        let mut reach = vec![vec![false; n]; n];
        for (j, list) in self.supports.iter().enumerate() {
            for &i in list {
                reach[j][i] = true;
            }
        }
        for k in 0..n {
            // Row k does not change in its own round (Warshall), so a copy of it serves.
            let via = reach[k].clone();
            for row in reach.iter_mut().filter(|row| row[k]) {
                for (r, v) in row.iter_mut().zip(&via) {
                    *r |= *v;
                }
            }
        }
        let together = |a: usize, b: usize| a == b || reach[a][b] && reach[b][a];
        let mut layer: Vec<Option<usize>> = vec![None; n];
        // Each pass places at least one unit (the condensation is acyclic): at most n passes.
        while layer.iter().any(Option::is_none) {
            for j in 0..n {
                if layer[j].is_some() {
                    continue;
                }
                let unit: Vec<usize> = (0..n).filter(|&k| together(j, k)).collect();
                let outside = unit
                    .iter()
                    .flat_map(|&m| &self.supports[m])
                    .filter(|&&i| !together(j, i));
                let mut at = Some(0);
                for &i in outside {
                    at = match (at, layer[i]) {
                        (Some(a), Some(l)) => Some(a.max(l + 1)),
                        _ => None,
                    };
                }
                if let Some(at) = at {
                    for &m in &unit {
                        layer[m] = Some(at);
                    }
                }
            }
        }
        let mut layers: Vec<Vec<usize>> = Vec::new();
        for (j, l) in layer.into_iter().enumerate() {
            let l = l.unwrap_or_default();
            if layers.len() <= l {
                layers.resize(l + 1, Vec::new());
            }
            layers[l].push(j);
        }
        layers
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn layers(supports: Vec<Vec<usize>>) -> Vec<Vec<usize>> {
        DependencyGraph::from_supports(supports).unwrap().layers()
    }

    #[test]
    fn a_chain_gives_one_layer_per_object() {
        // 2 on 0 on 1; the top also depends on the bottom (removal makes both fall).
        assert_eq!(
            layers(vec![vec![1], vec![], vec![0, 1]]),
            vec![vec![1], vec![0], vec![2]]
        );
    }

    #[test]
    fn an_object_waits_for_its_deepest_support() {
        // 3 rests on 0 (ground) and on 2, which rests on 1.
        assert_eq!(
            layers(vec![vec![], vec![], vec![1], vec![2, 0]]),
            vec![vec![0, 1], vec![2], vec![3]]
        );
    }

    #[test]
    fn objects_leaning_on_each_other_share_a_layer() {
        // 1 and 2 lean against each other on top of 0; 3 rests on 1.
        assert_eq!(
            layers(vec![vec![], vec![0, 2], vec![0, 1], vec![1]]),
            vec![vec![0], vec![1, 2], vec![3]]
        );
        // A cycle on the ground is layer 0.
        assert_eq!(layers(vec![vec![1], vec![0], vec![]]), vec![vec![0, 1, 2]]);
    }

    #[test]
    fn support_lists_are_checked_and_normalised() {
        let g = DependencyGraph::from_supports(vec![vec![], vec![0, 0], vec![1, 0]]).unwrap();
        assert_eq!(g.depends_on(2), &[0, 1]);
        assert_eq!(g.depends_on(1), &[0]);
        assert!(g.depends_on(7).is_empty());
        assert_eq!(
            DependencyGraph::from_supports(vec![vec![], vec![1]]),
            Err(InvalidSupport {
                object: 1,
                support: 1,
                objects: 2
            })
        );
        assert!(DependencyGraph::from_supports(vec![vec![3]]).is_err());
        assert!(
            DependencyGraph::from_supports(vec![])
                .unwrap()
                .layers()
                .is_empty()
        );
    }
}
