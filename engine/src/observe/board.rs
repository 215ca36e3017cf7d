//! The run's health in shared memory: an iceoryx2 blackboard the supervisor writes and a
//! stage that shows the run (a dashboard) reads.

use iceoryx2::prelude::*;

use crate::error::StageError;
use crate::observe::health::{LinkHealth, LinkReport, StageHealth, MAX_LINKS};
use crate::transport::ipc::{config, node, service_name, Svc};

const HEALTH_SERVICE: &str = "posewatch/health";

/// The run's health ([`StageHealth`], one entry a stage), which the
/// supervisor writes twice a second and a stage that shows it (a dashboard) reads when it
/// likes: a blackboard, so a reader always sees the latest and nobody queues for it.
pub struct HealthBoard {
    _service: iceoryx2::service::port_factory::blackboard::PortFactory<Svc, u32>,
    _writer: iceoryx2::port::writer::Writer<Svc, u32>,
    entries: Vec<iceoryx2::port::writer::EntryHandleMut<Svc, u32, StageHealth>>,
    links: Vec<iceoryx2::port::writer::EntryHandleMut<Svc, u32, LinkHealth>>,
}

/// The keys of the board's link entries follow the stages' at a distance no graph reaches.
const LINK_KEY: u32 = 1 << 20;

impl HealthBoard {
    /// Made by the supervisor before any stage starts, each entry its stage's index.
    pub fn create(node: &Node<Svc>, stages: usize) -> Result<HealthBoard, StageError> {
        let mut builder = node
            .service_builder(&service_name(HEALTH_SERVICE)?)
            .blackboard_creator::<u32>()
            .max_readers(2 * stages + 1)
            .max_nodes(3 * stages + 2);
        for k in 0..stages as u32 {
            builder = builder.add::<StageHealth>(k, StageHealth::starting(k));
        }
        for k in 0..MAX_LINKS as u32 {
            builder = builder.add::<LinkHealth>(LINK_KEY + k, bytemuck::Zeroable::zeroed());
        }
        let service =
            builder.create().map_err(|e| StageError::from(format!("cannot create `{HEALTH_SERVICE}`: {e:?}")))?;
        let writer = service
            .writer_builder()
            .create()
            .map_err(|e| StageError::from(format!("cannot write `{HEALTH_SERVICE}`: {e:?}")))?;
        let fail = |k: u32, e: &dyn std::fmt::Debug| StageError::from(format!("`{HEALTH_SERVICE}` entry {k}: {e:?}"));
        let entries = (0..stages as u32)
            .map(|k| writer.entry::<StageHealth>(&k).map_err(|e| fail(k, &e)))
            .collect::<Result<_, _>>()?;
        let links = (LINK_KEY..LINK_KEY + MAX_LINKS as u32)
            .map(|k| writer.entry::<LinkHealth>(&k).map_err(|e| fail(k, &e)))
            .collect::<Result<_, _>>()?;
        Ok(HealthBoard { _service: service, _writer: writer, entries, links })
    }

    pub fn write(&self, health: &[StageHealth]) {
        for (e, h) in self.entries.iter().zip(health) {
            e.update_with_copy(*h);
        }
    }

    /// The ports of the host's link (at most [`MAX_LINKS`] are shown).
    pub fn write_links(&self, links: &[LinkReport]) {
        for (e, r) in self.links.iter().zip(links) {
            e.update_with_copy(LinkHealth::of(r));
        }
    }
}

/// A reader of the [`HealthBoard`], in the thread that made it.
pub struct HealthView {
    _node: Node<Svc>,
    _service: iceoryx2::service::port_factory::blackboard::PortFactory<Svc, u32>,
    _reader: iceoryx2::port::reader::Reader<Svc, u32>,
    entries: Vec<iceoryx2::port::reader::EntryHandle<Svc, u32, StageHealth>>,
    links: Vec<iceoryx2::port::reader::EntryHandle<Svc, u32, LinkHealth>>,
}

impl HealthView {
    /// A node of its own, so that the view can live in any thread of a stage process.
    pub fn open(
        prefix: &str,
        root: &std::path::Path,
        node_name: &str,
        stages: usize,
    ) -> Result<HealthView, StageError> {
        let node = node(&config(prefix, root)?, node_name)?;
        let service = node
            .service_builder(&service_name(HEALTH_SERVICE)?)
            .blackboard_opener::<u32>()
            .open()
            .map_err(|e| StageError::from(format!("cannot open `{HEALTH_SERVICE}`: {e:?}")))?;
        let reader = service
            .reader_builder()
            .create()
            .map_err(|e| StageError::from(format!("cannot read `{HEALTH_SERVICE}`: {e:?}")))?;
        let fail = |k: u32, e: &dyn std::fmt::Debug| StageError::from(format!("`{HEALTH_SERVICE}` entry {k}: {e:?}"));
        let entries = (0..stages as u32)
            .map(|k| reader.entry::<StageHealth>(&k).map_err(|e| fail(k, &e)))
            .collect::<Result<_, _>>()?;
        let links = (LINK_KEY..LINK_KEY + MAX_LINKS as u32)
            .map(|k| reader.entry::<LinkHealth>(&k).map_err(|e| fail(k, &e)))
            .collect::<Result<_, _>>()?;
        Ok(HealthView { _node: node, _service: service, _reader: reader, entries, links })
    }

    pub fn read(&self, into: &mut [StageHealth], links: &mut [LinkHealth]) {
        for (h, e) in into.iter_mut().zip(&self.entries) {
            *h = *e.get();
        }
        for (l, e) in links.iter_mut().zip(&self.links) {
            *l = *e.get();
        }
    }
}
