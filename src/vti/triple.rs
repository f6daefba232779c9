//! The VTI triple in the contract's order (resistance, roughness, friction), one type for
//! every use: `Vti<f64>` for true values, `Vti<Option<f64>>` for measured or predicted ones
//! that may be missing; and [`VtiKind`], which of the three.

use serde::{Deserialize, Serialize};

/// Resistance, roughness and friction (contract section 3): rolling-resistance coefficient
/// C_rr (no unit), vertical disturbance per unit speed ρ (1/s), peak friction coefficient μ
/// (no unit).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Vti<T> {
    pub resistance: T,
    pub roughness: T,
    pub friction: T,
}

impl<T: Copy> Vti<T> {
    /// The value of `kind`.
    pub fn get(&self, kind: VtiKind) -> T {
        match kind {
            VtiKind::Resistance => self.resistance,
            VtiKind::Roughness => self.roughness,
            VtiKind::Friction => self.friction,
        }
    }

    /// The three values in the contract's order.
    pub fn to_array(self) -> [T; 3] {
        [self.resistance, self.roughness, self.friction]
    }

    /// The triple of three values in the contract's order.
    pub fn from_array([resistance, roughness, friction]: [T; 3]) -> Self {
        Vti {
            resistance,
            roughness,
            friction,
        }
    }

    /// Each value with its counterpart in `other`, through `f`.
    pub fn zip<U: Copy, V>(self, other: Vti<U>, mut f: impl FnMut(T, U) -> V) -> Vti<V> {
        Vti {
            resistance: f(self.resistance, other.resistance),
            roughness: f(self.roughness, other.roughness),
            friction: f(self.friction, other.friction),
        }
    }

    /// Each value through `f`.
    pub fn map<U>(self, mut f: impl FnMut(T) -> U) -> Vti<U> {
        Vti {
            resistance: f(self.resistance),
            roughness: f(self.roughness),
            friction: f(self.friction),
        }
    }
}

impl<T> Vti<T> {
    /// The value of `kind`, to change it.
    pub fn get_mut(&mut self, kind: VtiKind) -> &mut T {
        match kind {
            VtiKind::Resistance => &mut self.resistance,
            VtiKind::Roughness => &mut self.roughness,
            VtiKind::Friction => &mut self.friction,
        }
    }

    /// The three values in the contract's order, to change them.
    pub fn each_mut(&mut self) -> [&mut T; 3] {
        [
            &mut self.resistance,
            &mut self.roughness,
            &mut self.friction,
        ]
    }

    /// The three values in the contract's order, by reference.
    pub fn iter(&self) -> std::array::IntoIter<&T, 3> {
        [&self.resistance, &self.roughness, &self.friction].into_iter()
    }
}

/// The three values in the contract's order.
impl<T> IntoIterator for Vti<T> {
    type Item = T;
    type IntoIter = std::array::IntoIter<T, 3>;
    fn into_iter(self) -> Self::IntoIter {
        [self.resistance, self.roughness, self.friction].into_iter()
    }
}

/// By position in the contract's order (0 resistance, 1 roughness, 2 friction), for loops over
/// the three; [`VtiKind::index`] gives a kind's.
impl<T> std::ops::Index<usize> for Vti<T> {
    type Output = T;
    fn index(&self, k: usize) -> &T {
        match k {
            0 => &self.resistance,
            1 => &self.roughness,
            2 => &self.friction,
            _ => panic!("a VTI triple has 3 values, not {}", k + 1),
        }
    }
}

impl<T> std::ops::IndexMut<usize> for Vti<T> {
    fn index_mut(&mut self, k: usize) -> &mut T {
        match k {
            0 => &mut self.resistance,
            1 => &mut self.roughness,
            2 => &mut self.friction,
            _ => panic!("a VTI triple has 3 values, not {}", k + 1),
        }
    }
}

/// One of the three VTI values.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum VtiKind {
    /// Rolling-resistance coefficient C_rr; low is desirable.
    Resistance,
    /// Vertical disturbance per unit speed ρ (1/s); low is desirable.
    Roughness,
    /// Peak friction coefficient μ; high (grip) is desirable.
    Friction,
}

impl VtiKind {
    /// All three, in the order resistance, roughness, friction.
    pub const ALL: [VtiKind; 3] = [VtiKind::Resistance, VtiKind::Roughness, VtiKind::Friction];

    /// Lower-case display name ("resistance", "roughness", "friction").
    pub fn name(self) -> &'static str {
        match self {
            VtiKind::Resistance => "resistance",
            VtiKind::Roughness => "roughness",
            VtiKind::Friction => "friction",
        }
    }

    /// The index in the contract's order (0, 1, 2).
    pub fn index(self) -> usize {
        self as usize
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kinds_index_the_triple_in_the_contracts_order() {
        let v = Vti::from_array([0.1, 0.7, 0.5]);
        for (i, k) in VtiKind::ALL.into_iter().enumerate() {
            assert_eq!(k.index(), i);
            assert_eq!(v.get(k), v.to_array()[i]);
        }
        assert_eq!(v.map(|x| x > 0.3).to_array(), [false, true, true]);
        assert_eq!(v.zip(v, |a, b| a + b).to_array(), [0.2, 1.4, 1.0]);
        let json = serde_json::to_string(&Vti::<Option<f64>>::default()).unwrap();
        assert_eq!(
            json,
            r#"{"resistance":null,"roughness":null,"friction":null}"#
        );
    }
}
