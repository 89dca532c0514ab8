//! The coordinator library's own tests, against its public API: the store with explicit times, the configuration, run parameters, certificates, the accept loop's limits, the wire mapping and the rest.
mod activity;
mod certificates;
mod clock;
mod config;
mod connections;
mod dashboard;
mod dashboard_replays;
mod experiment;
mod lock;
mod monitoring;
mod oversized;
mod params;
mod service;
mod sqlite;
mod store;
mod store_migrations;
mod wire;
