//! The built-in objects: shapes and sizes of the paper's Amazon Picking Challenge 2016 objects
//! (measured on the APC meshes in `shared/data/apc2016`), masses of the real products, and
//! textures designed so that same-shaped objects look different and so that each object's
//! declared symmetries are exactly those of its *textured* appearance.
//!
//! Symmetry choices:
//! - Printed boxes, the coffee can, the water bottle and the glue bottle: none. Their shapes
//!   have 180° turns or rotations about an axis that map them onto themselves, but the printed
//!   labels tell those poses apart, so BOP lists no symmetry for them.
//! - `expo_eraser`: a 180° turn about z. The texture is painted point-symmetric on top and
//!   bottom and identical on opposite sides (no logo), while top (blue plastic) and bottom
//!   (felt) differ, so the box's other two 180° turns are broken.
//! - `rawlings_baseball`: the three 180° turns about x, y and z (the group D2). The stitched
//!   seam is the classic two-lobe curve, which has exactly these rotations; no logo is
//!   printed, so nothing breaks them. (Its rotoreflections are not rigid motions.)
//! - `scotch_duct_tape`: any rotation about z, and the 180° flip about x. Every part of the
//!   texture depends only on the distance from the axis and the distance from the mid-plane
//!   (layer rings, weave lines, cardboard core), so both survive.

use std::f64::consts::{FRAC_PI_2, PI, TAU};

use nalgebra::Vector3;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::paint::{Fill, Ink, Panel, Rgb, hash, mix, noise, shade};
use super::shapes::{ProfilePoint, Region, Shape, Site, cuboid, lathe, segment, steps};

/// A texture painter for one object.
pub(super) type Design = Box<dyn Fn(&Site) -> Rgb>;

/// The symmetry group of an object's appearance.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum SymmetryKind {
    None,
    /// 180° about z.
    HalfTurnZ,
    /// 180° about x, y and z.
    HalfTurnsXyz,
    /// Any rotation about z, and 180° about x.
    RingZ,
}

/// One built-in object.
pub(super) struct Spec {
    pub id: u32,
    pub name: &'static str,
    /// What it stands for, for the generated files' header.
    pub title: &'static str,
    /// Kilograms, of the real product.
    pub mass: f64,
    pub friction: f64,
    pub restitution: f64,
    pub symmetry: SymmetryKind,
    /// Why the symmetry is what it is (written into `object.toml`).
    pub symmetry_note: &'static str,
    pub shape: fn() -> Shape,
    pub design: fn(&mut ChaCha8Rng) -> Design,
}

/// Texture side, pixels: small enough for the repository (≤ 256), fine enough for a camera at
/// half a metre (about 1 px/mm on the largest faces).
pub(super) const TEXTURE_SIDE: u32 = 256;

const fn rgb(r: f64, g: f64, b: f64) -> Rgb {
    [r, g, b]
}

const WHITE: Rgb = rgb(245.0, 245.0, 242.0);
const BLACK: Rgb = rgb(25.0, 25.0, 28.0);

/// A colour varied slightly per seed, so the same design code never repeats exact colours.
fn vary(rng: &mut ChaCha8Rng, c: Rgb) -> Rgb {
    let f = rng.random_range(0.92..1.06);
    c.map(|v| (v * f).clamp(0.0, 255.0))
}

fn seed(rng: &mut ChaCha8Rng) -> u64 {
    rng.random::<u64>()
}

/// Paints box faces (0 +x, 1 −x, 2 +y, 3 −y = front, 4 +z = top, 5 −z) with one panel each.
fn box_design(panels: [Panel; 6]) -> Design {
    Box::new(move |site| match site.region {
        Region::Face(f) => panels[f].color(site.local, site.size),
        Region::Part(_) => WHITE,
    })
}

/// Paints lathe parts with one panel each, in profile order.
fn parts_design(panels: Vec<Panel>) -> Design {
    Box::new(move |site| match site.region {
        Region::Part(k) => panels[k.min(panels.len() - 1)].color(site.local, site.size),
        Region::Face(_) => WHITE,
    })
}

/// A block of printed text with an optional backing.
fn text(height: f64, rng: &mut ChaCha8Rng) -> Ink {
    Ink::Text {
        height,
        seed: seed(rng),
    }
}

fn barcode_on(panel: Panel, rect: [f64; 4], rng: &mut ChaCha8Rng) -> Panel {
    let [x0, y0, x1, y1] = rect;
    let pad = [x0 - 0.02, y0 - 0.02, x1 + 0.02, y1 + 0.02];
    panel
        .layer(pad, Ink::Solid, WHITE)
        .layer(rect, Ink::Barcode { seed: seed(rng) }, BLACK)
}

fn crayola(rng: &mut ChaCha8Rng) -> Design {
    let yellow = vary(rng, rgb(250.0, 205.0, 30.0));
    let green = vary(rng, rgb(0.0, 135.0, 65.0));
    let dark = shade(green, 0.6);
    let front = Panel::new(Fill::Vertical(shade(yellow, 0.93), yellow))
        .layer(
            [0.0, 0.36, 1.0, 0.62],
            Ink::Stripes {
                period: 0.008,
                duty: 0.5,
                angle: 0.6,
            },
            green,
        )
        .layer([0.08, 0.68, 0.92, 0.94], text(0.009, rng), dark)
        .layer(
            [0.1, 0.06, 0.9, 0.3],
            Ink::Stripes {
                period: 0.0085,
                duty: 0.6,
                angle: 0.0,
            },
            rgb(210.0, 40.0, 40.0),
        )
        .layer(
            [0.1, 0.06, 0.9, 0.18],
            Ink::Stripes {
                period: 0.0085,
                duty: 0.3,
                angle: 0.0,
            },
            rgb(40.0, 70.0, 200.0),
        );
    let back = barcode_on(
        Panel::new(Fill::Solid(yellow)).layer([0.08, 0.3, 0.92, 0.9], text(0.0025, rng), dark),
        [0.55, 0.06, 0.9, 0.2],
        rng,
    );
    let side_a = Panel::new(Fill::Solid(green))
        .layer(
            [0.0, 0.0, 1.0, 1.0],
            Ink::Stripes {
                period: 0.01,
                duty: 0.2,
                angle: FRAC_PI_2,
            },
            yellow,
        )
        .layer([0.1, 0.42, 0.9, 0.58], text(0.003, rng), WHITE);
    let side_b = Panel::new(Fill::Solid(green)).layer(
        [0.1, 0.1, 0.9, 0.9],
        Ink::Dots {
            spacing: 0.005,
            radius: 0.0013,
        },
        yellow,
    );
    let end = |rng: &mut ChaCha8Rng| {
        Panel::new(Fill::Solid(shade(yellow, 0.9)))
            .layer([0.0, 0.3, 1.0, 0.7], Ink::Solid, green)
            .layer([0.1, 0.38, 0.9, 0.62], text(0.0025, rng), yellow)
    };
    box_design([side_a, side_b, back, front, end(rng), end(rng)])
}

fn kleenex(rng: &mut ChaCha8Rng) -> Design {
    let blue = vary(rng, rgb(120.0, 170.0, 220.0));
    let pink = vary(rng, rgb(240.0, 150.0, 190.0));
    let navy = rgb(20.0, 50.0, 120.0);
    // Each side its own dot spacing: the cube's faces differ even where they carry no print.
    let mut sides: [Panel; 4] = std::array::from_fn(|_| {
        let spacing = rng.random_range(0.011..0.016);
        Panel::new(Fill::Vertical(shade(blue, 0.88), blue))
            .layer(
                [0.0, 0.0, 1.0, 1.0],
                Ink::Dots {
                    spacing,
                    radius: spacing * 0.28,
                },
                WHITE,
            )
            .layer(
                [0.0, 0.0, 1.0, 1.0],
                Ink::Dots {
                    spacing: spacing * 1.5,
                    radius: spacing * 0.16,
                },
                pink,
            )
    });
    sides[3] = sides[3]
        .clone()
        .layer([0.1, 0.08, 0.9, 0.32], Ink::Solid, WHITE)
        .layer([0.14, 0.11, 0.86, 0.29], text(0.007, rng), navy);
    sides[0] = sides[0]
        .clone()
        .layer([0.1, 0.75, 0.9, 0.92], text(0.004, rng), navy);
    sides[2] = barcode_on(sides[2].clone(), [0.6, 0.06, 0.9, 0.16], rng);
    let top = Panel::new(Fill::Solid(WHITE))
        .layer(
            [0.0, 0.0, 1.0, 1.0],
            Ink::Stripes {
                period: 0.02,
                duty: 0.08,
                angle: PI / 4.0,
            },
            blue,
        )
        .layer([0.22, 0.3, 0.78, 0.7], Ink::Disc, rgb(60.0, 62.0, 72.0))
        .layer(
            [0.34, 0.38, 0.66, 0.62],
            Ink::Disc,
            rgb(250.0, 250.0, 250.0),
        );
    let bottom = barcode_on(
        Panel::new(Fill::Solid(rgb(215.0, 218.0, 222.0))).layer(
            [0.1, 0.4, 0.9, 0.9],
            text(0.003, rng),
            navy,
        ),
        [0.35, 0.1, 0.65, 0.25],
        rng,
    );
    let [s0, s1, s2, s3] = sides;
    box_design([s0, s1, s2, s3, top, bottom])
}

fn dvd(rng: &mut ChaCha8Rng) -> Design {
    let navy = vary(rng, rgb(25.0, 30.0, 70.0));
    let purple = vary(rng, rgb(80.0, 40.0, 90.0));
    let cream = rgb(235.0, 225.0, 200.0);
    let case = rgb(30.0, 30.0, 36.0);
    let front = Panel::new(Fill::Vertical(navy, purple))
        .layer(
            [0.2, 0.24, 0.8, 0.7],
            Ink::Disc,
            vary(rng, rgb(190.0, 120.0, 90.0)),
        )
        .layer(
            [0.38, 0.42, 0.62, 0.62],
            Ink::Disc,
            rgb(230.0, 190.0, 160.0),
        )
        .layer([0.1, 0.76, 0.9, 0.95], text(0.012, rng), cream)
        .layer([0.1, 0.04, 0.9, 0.16], text(0.0025, rng), shade(cream, 0.8));
    let back = barcode_on(
        Panel::new(Fill::Solid(BLACK))
            .layer(
                [0.08, 0.62, 0.32, 0.76],
                Ink::Checks { size: 0.004 },
                rgb(110.0, 110.0, 120.0),
            )
            .layer([0.38, 0.62, 0.62, 0.76], Ink::Solid, shade(purple, 1.5))
            .layer(
                [0.68, 0.62, 0.92, 0.76],
                Ink::Stripes {
                    period: 0.003,
                    duty: 0.5,
                    angle: 0.3,
                },
                shade(navy, 2.5),
            )
            .layer(
                [0.08, 0.22, 0.92, 0.56],
                text(0.0022, rng),
                rgb(190.0, 190.0, 195.0),
            ),
        [0.66, 0.04, 0.92, 0.13],
        rng,
    );
    let spine = Panel::new(Fill::Vertical(navy, purple))
        .layer([0.15, 0.08, 0.85, 0.92], text(0.004, rng), cream)
        .layer([0.0, 0.95, 1.0, 0.97], Ink::Solid, rgb(200.0, 160.0, 60.0));
    let edge = |_: &mut ChaCha8Rng| {
        Panel::new(Fill::Solid(case)).layer(
            [0.0, 0.0, 1.0, 1.0],
            Ink::Stripes {
                period: 0.003,
                duty: 0.3,
                angle: 0.0,
            },
            shade(case, 1.6),
        )
    };
    box_design([spine, edge(rng), back, front, edge(rng), edge(rng)])
}

fn joke_book(rng: &mut ChaCha8Rng) -> Design {
    let orange = vary(rng, rgb(245.0, 130.0, 30.0));
    let yellow = vary(rng, rgb(255.0, 220.0, 60.0));
    let blue = vary(rng, rgb(30.0, 80.0, 200.0));
    let paper = rgb(245.0, 240.0, 225.0);
    let front = Panel::new(Fill::Solid(orange))
        .layer([0.0, 0.0, 1.0, 0.56], Ink::Checks { size: 0.012 }, yellow)
        .layer([0.3, 0.12, 0.7, 0.42], Ink::Disc, blue)
        .layer([0.06, 0.62, 0.94, 0.95], Ink::Solid, WHITE)
        .layer([0.1, 0.65, 0.9, 0.93], text(0.011, rng), blue);
    let back = barcode_on(
        Panel::new(Fill::Solid(yellow)).layer(
            [0.1, 0.22, 0.9, 0.92],
            text(0.003, rng),
            rgb(60.0, 40.0, 20.0),
        ),
        [0.6, 0.05, 0.9, 0.14],
        rng,
    );
    // Page edges: fine lines across the thickness.
    let pages_x = Panel::new(Fill::Solid(paper)).layer(
        [0.0, 0.0, 1.0, 1.0],
        Ink::Stripes {
            period: 0.0015,
            duty: 0.3,
            angle: 0.0,
        },
        shade(paper, 0.9),
    );
    let pages_z = Panel::new(Fill::Solid(paper)).layer(
        [0.0, 0.0, 1.0, 1.0],
        Ink::Stripes {
            period: 0.0015,
            duty: 0.3,
            angle: FRAC_PI_2,
        },
        shade(paper, 0.9),
    );
    let spine =
        Panel::new(Fill::Solid(blue)).layer([0.2, 0.08, 0.8, 0.92], text(0.005, rng), WHITE);
    box_design([pages_x, spine, back, front, pages_z.clone(), pages_z])
}

fn dove(rng: &mut ChaCha8Rng) -> Design {
    let navy = vary(rng, rgb(20.0, 40.0, 110.0));
    let gold = vary(rng, rgb(210.0, 170.0, 80.0));
    let sky = rgb(200.0, 220.0, 240.0);
    let top = Panel::new(Fill::Vertical(WHITE, sky))
        .layer([0.0, 0.42, 1.0, 0.5], Ink::Solid, gold)
        .layer(
            [0.0, 0.43, 1.0, 0.49],
            Ink::Stripes {
                period: 0.002,
                duty: 0.3,
                angle: FRAC_PI_2,
            },
            shade(gold, 1.15),
        )
        .layer([0.15, 0.56, 0.85, 0.82], text(0.008, rng), navy)
        .layer([0.42, 0.14, 0.58, 0.37], Ink::Disc, navy);
    let bottom = barcode_on(
        Panel::new(Fill::Solid(WHITE)).layer([0.1, 0.35, 0.9, 0.9], text(0.0025, rng), navy),
        [0.55, 0.08, 0.9, 0.22],
        rng,
    );
    let side = |band: f64, rng: &mut ChaCha8Rng| {
        Panel::new(Fill::Horizontal(navy, shade(navy, 1.4)))
            .layer([0.0, band, 1.0, band + 0.12], Ink::Solid, gold)
            .layer([0.08, 0.55, 0.92, 0.85], text(0.004, rng), WHITE)
    };
    box_design([
        side(0.1, rng),
        side(0.2, rng),
        side(0.3, rng),
        side(0.15, rng),
        top,
        bottom,
    ])
}

/// Point-symmetric fold of face coordinates: the half above the centre (or right of it on
/// the centre line) maps to its 180° image, so anything painted through it is invariant under
/// a half turn of the face about its centre.
fn fold(local: [f64; 2], size: [f64; 2]) -> [f64; 2] {
    let (x, y) = (local[0], local[1]);
    if y > size[1] / 2.0 || (y == size[1] / 2.0 && x > size[0] / 2.0) {
        [size[0] - x, size[1] - y]
    } else {
        local
    }
}

fn expo_eraser(rng: &mut ChaCha8Rng) -> Design {
    let blue = vary(rng, rgb(25.0, 60.0, 150.0));
    let light = shade(blue, 1.5);
    let felt = rgb(205.0, 205.0, 198.0);
    let top = Panel::new(Fill::Solid(blue))
        .layer(
            [0.0, 0.0, 1.0, 1.0],
            Ink::Stripes {
                period: 0.005,
                duty: 0.35,
                angle: 0.0,
            },
            light,
        )
        .layer([0.3, 0.25, 0.7, 0.75], Ink::Solid, WHITE)
        .layer(
            [0.33, 0.3, 0.67, 0.7],
            Ink::Dots {
                spacing: 0.004,
                radius: 0.0012,
            },
            blue,
        );
    let bottom = Panel::new(Fill::Solid(felt)).grain(0.14, seed(rng));
    let end = Panel::new(Fill::Solid(blue)).layer([0.0, 0.4, 1.0, 0.6], Ink::Solid, WHITE);
    let long = Panel::new(Fill::Solid(shade(blue, 0.85))).layer(
        [0.04, 0.3, 0.96, 0.7],
        Ink::Dots {
            spacing: 0.006,
            radius: 0.0015,
        },
        WHITE,
    );
    Box::new(move |site| match site.region {
        Region::Face(0 | 1) => end.color(site.local, site.size),
        Region::Face(2 | 3) => long.color(site.local, site.size),
        Region::Face(4) => top.color(fold(site.local, site.size), site.size),
        _ => bottom.color(fold(site.local, site.size), site.size),
    })
}

fn ticonderoga(rng: &mut ChaCha8Rng) -> Design {
    let yellow = vary(rng, rgb(250.0, 190.0, 20.0));
    let green = vary(rng, rgb(0.0, 110.0, 60.0));
    let mut front = Panel::new(Fill::Solid(yellow))
        .layer([0.0, 0.0, 0.3, 1.0], Ink::Solid, green)
        .layer([0.03, 0.5, 0.27, 0.9], text(0.008, rng), yellow)
        .layer([0.36, 0.84, 0.96, 0.97], text(0.008, rng), BLACK);
    for y in [0.12, 0.42, 0.68] {
        front = front
            .layer(
                [0.34, y + 0.03, 0.38, y + 0.09],
                Ink::Solid,
                rgb(220.0, 180.0, 120.0),
            )
            .layer(
                [0.38, y, 0.84, y + 0.12],
                Ink::Solid,
                rgb(240.0, 160.0, 0.0),
            )
            .layer(
                [0.84, y, 0.88, y + 0.12],
                Ink::Stripes {
                    period: 0.002,
                    duty: 0.5,
                    angle: 0.0,
                },
                rgb(190.0, 190.0, 190.0),
            )
            .layer(
                [0.88, y, 0.94, y + 0.12],
                Ink::Solid,
                rgb(240.0, 130.0, 150.0),
            );
    }
    let back = barcode_on(
        Panel::new(Fill::Solid(yellow)).layer(
            [0.06, 0.3, 0.7, 0.9],
            text(0.0028, rng),
            shade(green, 0.7),
        ),
        [0.75, 0.1, 0.95, 0.3],
        rng,
    );
    let side = |rng: &mut ChaCha8Rng| {
        Panel::new(Fill::Solid(green))
            .layer(
                [0.0, 0.0, 1.0, 1.0],
                Ink::Stripes {
                    period: 0.006,
                    duty: 0.25,
                    angle: 0.0,
                },
                yellow,
            )
            .grain(0.03, seed(rng))
    };
    box_design([side(rng), side(rng), side(rng), side(rng), front, back])
}

fn folgers(rng: &mut ChaCha8Rng) -> Design {
    let red = vary(rng, rgb(200.0, 30.0, 35.0));
    let dark = shade(red, 0.7);
    let gold = rgb(225.0, 180.0, 70.0);
    let side = barcode_on(
        Panel::new(Fill::Solid(dark))
            .layer([0.0, 0.12, 1.0, 0.88], Ink::Solid, red)
            .layer([0.0, 0.6, 1.0, 0.64], Ink::Solid, gold)
            .layer([0.05, 0.66, 0.45, 0.85], text(0.014, rng), WHITE)
            .layer([0.1, 0.18, 0.4, 0.56], Ink::Disc, rgb(240.0, 200.0, 120.0))
            .layer([0.15, 0.18, 0.35, 0.4], Ink::Disc, rgb(120.0, 60.0, 30.0))
            .layer([0.52, 0.2, 0.95, 0.56], text(0.003, rng), WHITE),
        [0.6, 0.14, 0.74, 0.18],
        rng,
    );
    let lid = Panel::new(Fill::Solid(dark))
        .layer(
            [0.0, 0.0, 1.0, 1.0],
            Ink::Stripes {
                period: 0.004,
                duty: 0.3,
                angle: FRAC_PI_2,
            },
            shade(dark, 0.8),
        )
        .layer([0.0, 0.3, 1.0, 0.45], text(0.004, rng), gold);
    let base = Panel::new(Fill::Solid(rgb(120.0, 120.0, 125.0))).layer(
        [0.0, 0.0, 1.0, 1.0],
        Ink::Stripes {
            period: 0.006,
            duty: 0.2,
            angle: FRAC_PI_2,
        },
        rgb(95.0, 95.0, 100.0),
    );
    parts_design(vec![base, side, lid])
}

fn duct_tape(rng: &mut ChaCha8Rng) -> Design {
    let silver = vary(rng, rgb(172.0, 174.0, 178.0));
    let cardboard = vary(rng, rgb(165.0, 125.0, 80.0));
    let noise_seed = seed(rng);
    let (ri, ro, half_height) = (TAPE_INNER, TAPE_OUTER, TAPE_WIDTH / 2.0);
    // Everything below depends only on the distance from the axis, the distance from the
    // mid-plane and which kind of face the point is on: invariant under any turn about z and
    // the flip about x.
    Box::new(move |site| {
        let r = site.p.x.hypot(site.p.y);
        let az = site.p.z.abs();
        let radial = if r > 0.0 {
            (site.p.x * site.n.x + site.p.y * site.n.y) / r
        } else {
            0.0
        };
        if site.n.z.abs() > 0.7 {
            // Roll side: a cardboard core, then wound layers with a darker outer band.
            let t = (r - ri) / (ro - ri);
            let grain = noise(noise_seed, r / 0.0007, 0.5) - 0.5;
            if t < 0.25 {
                shade(cardboard, 0.9 + 0.2 * grain)
            } else {
                let layers = if (r / 0.0009).rem_euclid(1.0) < 0.35 {
                    0.9
                } else {
                    1.0
                };
                let edge = if t > 0.93 { 0.8 } else { 1.0 };
                shade(silver, layers * edge * (1.0 + 0.12 * grain))
            }
        } else if radial > 0.0 {
            // Outer wall: the tape's woven backing.
            let weave = if (az / 0.0012).rem_euclid(1.0) < 0.4 {
                0.92
            } else {
                1.0
            };
            let edge = if az > half_height - 0.002 { 0.85 } else { 1.0 };
            let grain = noise(noise_seed ^ 1, az / 0.002, 0.5) - 0.5;
            shade(silver, weave * edge * (1.0 + 0.1 * grain))
        } else {
            // Inner wall: the cardboard core.
            let fibre = noise(noise_seed ^ 2, az / 0.0015, 0.5);
            mix(shade(cardboard, 0.8), cardboard, fibre)
        }
    })
}

/// The baseball's seam: the closed curve (a cos t + b cos 3t, a sin t − b sin 3t,
/// 2√(ab) sin 2t) on the unit sphere (a + b = 1), invariant under the half turns about x, y
/// and z, with `STITCHES` stitches at t = (k + ½)·2π/STITCHES (an even count, so the stitch
/// set is invariant too).
const SEAM_B: f64 = 0.3;
const STITCHES: usize = 108;
/// Coarse samples of the seam for the nearest-point search (about 1 mm apart on the ball),
/// refined around the nearest one.
const SEAM_SAMPLES: usize = 256;

fn seam(t: f64) -> Vector3<f64> {
    let (a, b) = (1.0 - SEAM_B, SEAM_B);
    Vector3::new(
        a * t.cos() + b * (3.0 * t).cos(),
        a * t.sin() - b * (3.0 * t).sin(),
        2.0 * (a * b).sqrt() * (2.0 * t).sin(),
    )
}

fn baseball(rng: &mut ChaCha8Rng) -> Design {
    let leather = vary(rng, rgb(238.0, 232.0, 215.0));
    let red = vary(rng, rgb(190.0, 30.0, 40.0));
    let grain_seed = seed(rng);
    let curve: Vec<Vector3<f64>> = (0..SEAM_SAMPLES)
        .map(|i| seam(TAU * i as f64 / SEAM_SAMPLES as f64))
        .collect();
    Box::new(move |site| {
        // The canonical representative of the point under the half turns (x ≥ 0, y ≥ 0):
        // painting through it makes the texture exactly invariant, grain included.
        let p = site.p;
        let q = match (p.x < 0.0, p.y < 0.0) {
            (true, true) => Vector3::new(-p.x, -p.y, p.z),
            (true, false) => Vector3::new(-p.x, p.y, -p.z),
            (false, true) => Vector3::new(p.x, -p.y, -p.z),
            (false, false) => p,
        };
        let radius = BALL_RADIUS;
        let dir = q.try_normalize(1e-12).unwrap_or(Vector3::z());
        let (nearest, _) = curve
            .iter()
            .enumerate()
            .map(|(i, c)| (i, (c - dir).norm_squared()))
            .fold(
                (0, f64::INFINITY),
                |best, x| if x.1 < best.1 { x } else { best },
            );
        let coarse = TAU / SEAM_SAMPLES as f64;
        let (t, across) = (-8..=8)
            .map(|k| {
                let t = coarse * (nearest as f64 + k as f64 / 8.0);
                (t, (seam(t) - dir).norm() * radius)
            })
            .fold(
                (0.0, f64::INFINITY),
                |best, x| if x.1 < best.1 { x } else { best },
            );
        let grain = noise(grain_seed, q.x / 0.002 + q.z / 0.003, q.y / 0.002) - 0.5;
        let mut c = shade(leather, 1.0 + 0.06 * grain);
        if across < 0.0006 {
            c = shade(leather, 0.7); // the seam groove
        }
        // Stitches: short bars across the seam, centred on it.
        let speed = (seam(t + 1e-4) - seam(t - 1e-4)).norm() / 2e-4 * radius;
        let step = TAU / STITCHES as f64;
        let k = (t / step - 0.5).round();
        let along = (t - (k + 0.5) * step).abs() * speed;
        if along < 0.0007 && across > 0.0009 && across < 0.0042 {
            c = red;
        }
        c
    })
}

fn dasani(rng: &mut ChaCha8Rng) -> Design {
    let clear = vary(rng, rgb(185.0, 215.0, 232.0));
    let blue = vary(rng, rgb(20.0, 90.0, 190.0));
    let cap = vary(rng, rgb(30.0, 70.0, 170.0));
    let bottom = Panel::new(Fill::Solid(shade(clear, 0.92))).layer(
        [0.0, 0.0, 1.0, 1.0],
        Ink::Stripes {
            period: 0.004,
            duty: 0.25,
            angle: FRAC_PI_2,
        },
        shade(clear, 0.8),
    );
    let side = Panel::new(Fill::Vertical(shade(clear, 0.95), shade(clear, 1.08)))
        .layer(
            [0.0, 0.0, 1.0, 0.3],
            Ink::Stripes {
                period: 0.008,
                duty: 0.15,
                angle: FRAC_PI_2,
            },
            shade(clear, 0.9),
        )
        // The label wraps all round; its front half is a white panel with the name, its back
        // half blue with droplets, so a turn about the axis shows.
        .layer([0.0, 0.36, 1.0, 0.86], Ink::Solid, blue)
        .layer([0.04, 0.4, 0.5, 0.82], Ink::Solid, WHITE)
        .layer([0.07, 0.52, 0.47, 0.78], text(0.012, rng), blue)
        .layer([0.07, 0.42, 0.47, 0.5], text(0.0025, rng), shade(blue, 0.8))
        .layer(
            [0.55, 0.4, 0.98, 0.82],
            Ink::Dots {
                spacing: 0.006,
                radius: 0.0015,
            },
            shade(clear, 1.1),
        );
    let shoulder = Panel::new(Fill::Vertical(shade(clear, 1.08), shade(clear, 0.98))).layer(
        [0.0, 0.0, 1.0, 1.0],
        Ink::Stripes {
            period: 0.006,
            duty: 0.15,
            angle: 0.0,
        },
        shade(clear, 1.12),
    );
    let cap_side = Panel::new(Fill::Solid(cap)).layer(
        [0.0, 0.0, 1.0, 1.0],
        Ink::Stripes {
            period: 0.0015,
            duty: 0.5,
            angle: 0.0,
        },
        shade(cap, 0.75),
    );
    let cap_top = Panel::new(Fill::Solid(cap)).layer([0.0, 0.2, 1.0, 0.6], text(0.003, rng), WHITE);
    parts_design(vec![bottom, side, shoulder, cap_side, cap_top])
}

fn elmers(rng: &mut ChaCha8Rng) -> Design {
    let orange = vary(rng, rgb(240.0, 120.0, 20.0));
    let body = Panel::new(Fill::Solid(WHITE))
        // Front label on the +y face (θ around 90°, a quarter of the way round).
        .layer([0.1, 0.12, 0.4, 0.88], Ink::Solid, orange)
        .layer([0.12, 0.5, 0.38, 0.82], text(0.006, rng), WHITE)
        .layer([0.2, 0.18, 0.3, 0.42], Ink::Disc, WHITE)
        // Back label on −y: directions and a barcode.
        .layer([0.62, 0.3, 0.88, 0.88], text(0.0022, rng), BLACK)
        .layer(
            [0.66, 0.12, 0.84, 0.24],
            Ink::Barcode { seed: seed(rng) },
            BLACK,
        );
    let white = Panel::new(Fill::Solid(WHITE));
    let cap = Panel::new(Fill::Solid(orange)).layer(
        [0.0, 0.0, 1.0, 1.0],
        Ink::Stripes {
            period: 0.002,
            duty: 0.4,
            angle: 0.0,
        },
        shade(orange, 0.8),
    );
    let nozzle = Panel::new(Fill::Solid(WHITE)).layer([0.0, 0.6, 1.0, 0.75], Ink::Solid, orange);
    parts_design(vec![
        white.clone(),
        body,
        white,
        cap.clone(),
        cap.clone(),
        nozzle,
        cap,
    ])
}

// Sizes, metres (from the APC 2016 meshes).
const TAPE_INNER: f64 = 0.038;
const TAPE_OUTER: f64 = 0.048;
const TAPE_WIDTH: f64 = 0.049;
const BALL_RADIUS: f64 = 0.035;

/// Segments around every lathe shape (a multiple of 4).
const AROUND: usize = 64;

/// A closed cylinder (or elliptic cylinder) profile: bottom cap, wall, top cap.
fn can_profile(rx: f64, ry: f64, height: f64) -> Vec<Vec<ProfilePoint>> {
    let (z0, z1) = (-height / 2.0, height / 2.0);
    let cap_rings = steps(rx.max(ry), 0.013);
    vec![
        segment([0.0, 0.0, z0], [rx, ry, z0], cap_rings),
        segment([rx, ry, z0], [rx, ry, z1], steps(height, 0.01)),
        segment([rx, ry, z1], [0.0, 0.0, z1], cap_rings),
    ]
}

fn folgers_shape() -> Shape {
    lathe(can_profile(0.052, 0.052, 0.140), AROUND)
}

fn tape_shape() -> Shape {
    let (ri, ro, h) = (TAPE_INNER, TAPE_OUTER, TAPE_WIDTH / 2.0);
    lathe(
        vec![
            segment([ri, ri, -h], [ro, ro, -h], 2),
            segment([ro, ro, -h], [ro, ro, h], 5),
            segment([ro, ro, h], [ri, ri, h], 2),
            segment([ri, ri, h], [ri, ri, -h], 5),
        ],
        AROUND,
    )
}

fn baseball_shape() -> Shape {
    let rings = 24;
    let profile = (0..=rings)
        .map(|i| {
            let (s, c) = (PI * i as f64 / rings as f64).sin_cos();
            let r = if i == 0 || i == rings {
                0.0
            } else {
                BALL_RADIUS * s
            };
            [r, r, -BALL_RADIUS * c]
        })
        .collect();
    lathe(vec![profile], 48)
}

fn dasani_shape() -> Shape {
    // Body radius 32.5 mm up to the shoulder, a smooth shoulder to the 14.3 mm neck, a 20.5 mm
    // cap; 195 mm tall.
    let (r, neck, z0, z_shoulder, z_neck, z1) = (0.0325, 0.0143, -0.0975, 0.028, 0.077, 0.0975);
    let shoulder: Vec<ProfilePoint> = (0..=10)
        .map(|i| {
            let f = i as f64 / 10.0;
            let radius = neck + (r - neck) * (0.5 + 0.5 * (PI * f).cos());
            [radius, radius, z_shoulder + f * (z_neck - z_shoulder)]
        })
        .collect();
    lathe(
        vec![
            segment([0.0, 0.0, z0], [r, r, z0], 3),
            segment([r, r, z0], [r, r, z_shoulder], steps(z_shoulder - z0, 0.01)),
            shoulder,
            segment([neck, neck, z_neck], [neck, neck, z1], 3),
            segment([neck, neck, z1], [0.0, 0.0, z1], 2),
        ],
        AROUND,
    )
}

fn elmers_shape() -> Shape {
    // A flat bottle, 64 × 30 mm, 97 mm body; a 28.4 mm round cap and a nozzle; 145 mm tall.
    let (a, b, cap) = (0.032, 0.015, 0.0142);
    let z0 = -0.0725;
    let z_body = z0 + 0.097;
    let (z_cap, z_cap_top, z_nozzle) = (z_body + 0.0025, 0.045, 0.046);
    lathe(
        vec![
            segment([0.0, 0.0, z0], [a, b, z0], 3),
            segment([a, b, z0], [a, b, z_body], steps(z_body - z0, 0.01)),
            segment([a, b, z_body], [cap, cap, z_cap], 2),
            segment([cap, cap, z_cap], [cap, cap, z_cap_top], 3),
            segment([cap, cap, z_cap_top], [0.006, 0.006, z_nozzle], 1),
            segment([0.006, 0.006, z_nozzle], [0.0012, 0.0012, 0.0715], 3),
            segment([0.0012, 0.0012, 0.0715], [0.0, 0.0, 0.0725], 1),
        ],
        AROUND,
    )
}

macro_rules! cuboid_shape {
    ($name:ident, $x:expr, $y:expr, $z:expr) => {
        fn $name() -> Shape {
            cuboid([$x, $y, $z], TEXTURE_SIDE)
        }
    };
}

// Boxes stand upright: x width, y depth, z height (the front face is −y).
cuboid_shape!(crayola_shape, 0.071, 0.022, 0.095);
cuboid_shape!(kleenex_shape, 0.112, 0.110, 0.128);
cuboid_shape!(dvd_shape, 0.135, 0.016, 0.192);
cuboid_shape!(joke_book_shape, 0.108, 0.010, 0.178);
// Flat packs lie on their largest face: z is the thickness.
cuboid_shape!(dove_shape, 0.091, 0.065, 0.037);
cuboid_shape!(eraser_shape, 0.130, 0.055, 0.035);
cuboid_shape!(pencils_shape, 0.215, 0.095, 0.010);

const PRINTED: &str = "none: the printed label tells apart the poses the shape alone would confuse";

/// The built-in objects, in id order.
pub(super) fn specs() -> Vec<Spec> {
    vec![
        Spec {
            id: 1,
            name: "crayola_24_ct",
            title: "Crayola crayons, 24 count box",
            mass: 0.14,
            friction: 0.5,
            restitution: 0.1,
            symmetry: SymmetryKind::None,
            symmetry_note: PRINTED,
            shape: crayola_shape,
            design: crayola,
        },
        Spec {
            id: 2,
            name: "kleenex_tissue_box",
            title: "Kleenex tissue box (cube)",
            mass: 0.17,
            friction: 0.5,
            restitution: 0.1,
            symmetry: SymmetryKind::None,
            symmetry_note: PRINTED,
            shape: kleenex_shape,
            design: kleenex,
        },
        Spec {
            id: 3,
            name: "jane_eyre_dvd",
            title: "Jane Eyre DVD case",
            mass: 0.11,
            friction: 0.4,
            restitution: 0.1,
            symmetry: SymmetryKind::None,
            symmetry_note: PRINTED,
            shape: dvd_shape,
            design: dvd,
        },
        Spec {
            id: 4,
            name: "laugh_out_loud_joke_book",
            title: "Laugh-Out-Loud joke book (paperback)",
            mass: 0.12,
            friction: 0.5,
            restitution: 0.05,
            symmetry: SymmetryKind::None,
            symmetry_note: PRINTED,
            shape: joke_book_shape,
            design: joke_book,
        },
        Spec {
            id: 5,
            name: "dove_beauty_bar",
            title: "Dove beauty bar in its box",
            mass: 0.125,
            friction: 0.5,
            restitution: 0.1,
            symmetry: SymmetryKind::None,
            symmetry_note: PRINTED,
            shape: dove_shape,
            design: dove,
        },
        Spec {
            id: 6,
            name: "expo_eraser",
            title: "Expo dry-erase board eraser",
            mass: 0.045,
            friction: 0.7,
            restitution: 0.2,
            symmetry: SymmetryKind::HalfTurnZ,
            symmetry_note: "180 deg about z: no logo; top and bottom painted point-symmetric, opposite sides alike; the blue top and felt bottom break the other half turns",
            shape: eraser_shape,
            design: expo_eraser,
        },
        Spec {
            id: 7,
            name: "ticonderoga_12_pencils",
            title: "Ticonderoga pencils, box of 12",
            mass: 0.09,
            friction: 0.5,
            restitution: 0.1,
            symmetry: SymmetryKind::None,
            symmetry_note: PRINTED,
            shape: pencils_shape,
            design: ticonderoga,
        },
        Spec {
            id: 8,
            name: "folgers_classic_roast_coffee",
            title: "Folgers Classic Roast coffee canister",
            mass: 0.38,
            friction: 0.4,
            restitution: 0.15,
            symmetry: SymmetryKind::None,
            symmetry_note: PRINTED,
            shape: folgers_shape,
            design: folgers,
        },
        Spec {
            id: 9,
            name: "scotch_duct_tape",
            title: "Scotch duct tape roll",
            mass: 0.2,
            friction: 0.8,
            restitution: 0.2,
            symmetry: SymmetryKind::RingZ,
            symmetry_note: "any turn about z and 180 deg about x: the texture depends only on the distance from the axis and from the mid-plane",
            shape: tape_shape,
            design: duct_tape,
        },
        Spec {
            id: 10,
            name: "rawlings_baseball",
            title: "Rawlings baseball",
            mass: 0.145,
            friction: 0.6,
            restitution: 0.5,
            symmetry: SymmetryKind::HalfTurnsXyz,
            symmetry_note: "180 deg about x, y and z: the rotations of the two-lobe seam; no logo printed",
            shape: baseball_shape,
            design: baseball,
        },
        Spec {
            id: 11,
            name: "dasani_water_bottle",
            title: "Dasani water bottle, 500 ml",
            mass: 0.52,
            friction: 0.4,
            restitution: 0.3,
            symmetry: SymmetryKind::None,
            symmetry_note: PRINTED,
            shape: dasani_shape,
            design: dasani,
        },
        Spec {
            id: 12,
            name: "elmers_school_glue",
            title: "Elmer's washable school glue, 4 oz",
            mass: 0.14,
            friction: 0.4,
            restitution: 0.25,
            symmetry: SymmetryKind::None,
            symmetry_note: PRINTED,
            shape: elmers_shape,
            design: elmers,
        },
    ]
}

/// The seed of one object's design, from the library seed and the object's id.
pub(super) fn design_rng(library_seed: u64, id: u32) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(hash(library_seed, id as i64, 0x000b_1ec7))
}
