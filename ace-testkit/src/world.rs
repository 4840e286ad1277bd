//! A 2-D fake world the test doubles share: square objects on an image, zones, and scripted
//! physics faults. Deterministic; no rendering, no physics engine.

use std::collections::{BTreeMap, VecDeque};
use std::sync::{Arc, Mutex};

use ace_core::mask::{BBox, BinaryMask, PixelPoint};

/// One square object in the fake world.
#[derive(Debug, Clone, PartialEq)]
pub struct FakeObject {
    /// Identity (also the grounder's object id).
    pub id: String,
    /// What the grounder calls it.
    pub label: String,
    /// Attributes the grounder matches on and the survey reports (e.g. `value = "7"`).
    pub attributes: BTreeMap<String, String>,
    /// Top-left corner, pixels.
    pub x: i32,
    /// Top-left corner, pixels.
    pub y: i32,
    /// Side length, pixels.
    pub size: u32,
    /// Whether the camera sees it.
    pub visible: bool,
    /// Fill colour.
    pub rgb: [u8; 3],
}

impl FakeObject {
    /// Its region on a `w`×`h` image.
    pub fn mask(&self, w: u32, h: u32) -> BinaryMask {
        let x0 = self.x.max(0) as u32;
        let y0 = self.y.max(0) as u32;
        let x1 = (self.x + self.size as i32).clamp(0, w as i32) as u32;
        let y1 = (self.y + self.size as i32).clamp(0, h as i32) as u32;
        BinaryMask::rect(w, h, BBox { x0, y0, x1, y1 })
    }

    /// Its centre.
    pub fn centre(&self) -> PixelPoint {
        PixelPoint::new(
            self.x as f32 + self.size as f32 / 2.0 - 0.5,
            self.y as f32 + self.size as f32 / 2.0 - 0.5,
        )
    }
}

/// A named rectangular zone.
#[derive(Debug, Clone, PartialEq)]
pub struct FakeZone {
    /// Its name (`"slot 1"`, `"left area"`).
    pub name: String,
    /// Its rectangle.
    pub rect: BBox,
}

/// What happens to the next pick-and-place the fake arm completes.
#[derive(Debug, Clone, PartialEq)]
pub enum TransferFault {
    /// The grasp misses: the object stays.
    Miss,
    /// The object lands off target by `(dx, dy)` pixels.
    Offset(i32, i32),
    /// The object disappears from view (fell off the table, someone took it).
    Vanish,
}

/// A transfer the fake policy planned and the fake arm carries out on its trigger command.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Transfer {
    pub(crate) object: String,
    pub(crate) to: PixelPoint,
    pub(crate) trigger: Vec<f64>,
}

/// The shared state; reach it through [`FakeWorld`].
#[derive(Debug)]
pub struct WorldState {
    /// Image width.
    pub width: u32,
    /// Image height.
    pub height: u32,
    /// Objects.
    pub objects: Vec<FakeObject>,
    /// Zones.
    pub zones: Vec<FakeZone>,
    /// Faults applied to the next transfers, in order; `None` once empty (transfers succeed).
    pub faults: VecDeque<TransferFault>,
    pub(crate) pending: Option<Transfer>,
    /// Frames captured so far.
    pub frames: u64,
    /// What each capture asked the camera for, in order ([`ace_core::Channels::ALL`] for a plain
    /// `capture`).
    pub asked: Vec<ace_core::Channels>,
    /// What happened, in order (`"review …"`, `"approve …"`, `"send"`, `"stop"`, …), shared by
    /// every double so tests can check ordering across backends.
    pub log: Vec<String>,
}

/// A handle on the shared fake world.
#[derive(Debug, Clone)]
pub struct FakeWorld(pub Arc<Mutex<WorldState>>);

impl FakeWorld {
    /// An empty world of `width`×`height` pixels.
    pub fn new(width: u32, height: u32) -> Self {
        FakeWorld(Arc::new(Mutex::new(WorldState {
            width,
            height,
            objects: Vec::new(),
            zones: Vec::new(),
            faults: VecDeque::new(),
            pending: None,
            frames: 0,
            asked: Vec::new(),
            log: Vec::new(),
        })))
    }

    /// The paper's formula table in miniature: cubes 1–9, `+`, `-`, `=` in a row, and five
    /// slots plus a left and a right area, on a 160×120 image.
    pub fn number_cubes() -> Self {
        let w = FakeWorld::new(160, 120);
        let mut x = 4;
        for (i, (id, value, kind)) in [
            ("cube_1", "1", "digit"),
            ("cube_2", "2", "digit"),
            ("cube_3", "3", "digit"),
            ("cube_4", "4", "digit"),
            ("cube_5", "5", "digit"),
            ("cube_6", "6", "digit"),
            ("cube_7", "7", "digit"),
            ("cube_plus", "+", "operator"),
            ("cube_minus", "-", "operator"),
            ("cube_equals", "=", "operator"),
        ]
        .into_iter()
        .enumerate()
        {
            w.add_object(FakeObject {
                id: id.into(),
                label: format!("{value} cube"),
                attributes: [
                    ("value".to_string(), value.to_string()),
                    ("kind".to_string(), kind.to_string()),
                ]
                .into(),
                x,
                y: 10 + (i as i32 % 2) * 14,
                size: 10,
                visible: true,
                rgb: [40 + 20 * i as u8, 200 - 15 * i as u8, 90],
            });
            x += 15;
        }
        for (i, name) in ["slot 1", "slot 2", "slot 3", "slot 4", "slot 5"]
            .iter()
            .enumerate()
        {
            let x0 = 20 + 24 * i as u32;
            w.add_zone(
                name,
                BBox {
                    x0,
                    y0: 80,
                    x1: x0 + 16,
                    y1: 96,
                },
            );
        }
        w.add_zone(
            "left area",
            BBox {
                x0: 0,
                y0: 44,
                x1: 60,
                y1: 76,
            },
        );
        w.add_zone(
            "right area",
            BBox {
                x0: 100,
                y0: 44,
                x1: 160,
                y1: 76,
            },
        );
        w
    }

    /// Adds an object.
    pub fn add_object(&self, o: FakeObject) {
        self.0.lock().unwrap().objects.push(o);
    }

    /// Adds a zone.
    pub fn add_zone(&self, name: &str, rect: BBox) {
        self.0.lock().unwrap().zones.push(FakeZone {
            name: name.into(),
            rect,
        });
    }

    /// Queues faults for the next transfers.
    pub fn push_faults(&self, faults: impl IntoIterator<Item = TransferFault>) {
        self.0.lock().unwrap().faults.extend(faults);
    }

    /// A copy of the object `id`.
    pub fn object(&self, id: &str) -> Option<FakeObject> {
        self.0
            .lock()
            .unwrap()
            .objects
            .iter()
            .find(|o| o.id == id)
            .cloned()
    }

    /// Moves an object's top-left corner ("someone nudged it").
    pub fn nudge(&self, id: &str, dx: i32, dy: i32) {
        let mut s = self.0.lock().unwrap();
        if let Some(o) = s.objects.iter_mut().find(|o| o.id == id) {
            o.x += dx;
            o.y += dy;
        }
    }

    /// The centre of zone `name`.
    pub fn zone_centre(&self, name: &str) -> Option<PixelPoint> {
        let s = self.0.lock().unwrap();
        s.zones.iter().find(|z| z.name == name).map(|z| {
            PixelPoint::new(
                (z.rect.x0 + z.rect.x1) as f32 / 2.0 - 0.5,
                (z.rect.y0 + z.rect.y1) as f32 / 2.0 - 0.5,
            )
        })
    }

    /// Whether object `id` lies (by centre) inside zone `zone`.
    pub fn in_zone(&self, id: &str, zone: &str) -> bool {
        let s = self.0.lock().unwrap();
        let (Some(o), Some(z)) = (
            s.objects.iter().find(|o| o.id == id),
            s.zones.iter().find(|z| z.name == zone),
        ) else {
            return false;
        };
        let c = o.centre();
        o.visible
            && c.x >= z.rect.x0 as f32
            && c.x < z.rect.x1 as f32
            && c.y >= z.rect.y0 as f32
            && c.y < z.rect.y1 as f32
    }

    /// Appends to the shared log.
    pub fn log(&self, entry: impl Into<String>) {
        self.0.lock().unwrap().log.push(entry.into());
    }

    /// A copy of the shared log.
    pub fn log_entries(&self) -> Vec<String> {
        self.0.lock().unwrap().log.clone()
    }

    /// The visible object whose region overlaps `region` most.
    pub fn object_under(&self, region: &BinaryMask) -> Option<String> {
        let s = self.0.lock().unwrap();
        let mut best: Option<(usize, String)> = None;
        for o in s.objects.iter().filter(|o| o.visible) {
            let inter = o
                .mask(s.width, s.height)
                .intersection_area(region)
                .unwrap_or(0);
            if inter > 0 && best.as_ref().is_none_or(|(b, _)| inter > *b) {
                best = Some((inter, o.id.clone()));
            }
        }
        best.map(|(_, id)| id)
    }

    pub(crate) fn plan_transfer(&self, t: Transfer) {
        self.0.lock().unwrap().pending = Some(t);
    }

    /// Applies the pending transfer if `positions` is its trigger command.
    pub(crate) fn on_command(&self, positions: &[f64]) {
        let mut s = self.0.lock().unwrap();
        let fire = s
            .pending
            .as_ref()
            .is_some_and(|t| t.trigger.as_slice() == positions);
        if !fire {
            return;
        }
        let Some(t) = s.pending.take() else { return };
        let fault = s.faults.pop_front();
        s.log.push(format!("transfer {} {:?}", t.object, fault));
        if let Some(o) = s.objects.iter_mut().find(|o| o.id == t.object) {
            let half = o.size as f32 / 2.0 - 0.5;
            let (tx, ty) = (
                (t.to.x - half).round() as i32,
                (t.to.y - half).round() as i32,
            );
            match fault {
                None => (o.x, o.y) = (tx, ty),
                Some(TransferFault::Miss) => {}
                Some(TransferFault::Offset(dx, dy)) => (o.x, o.y) = (tx + dx, ty + dy),
                Some(TransferFault::Vanish) => o.visible = false,
            }
        }
    }
}
