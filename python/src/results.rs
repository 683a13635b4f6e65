//! `evovis.Results`: the results database (SQLite file, `sqlite://…` or `postgres://…`) from
//! Python: read-only SQL as lists of dicts or NumPy columns, the queue's status, submitting a
//! spec and cancelling a job, through the same library calls as `evovis query | status |
//! submit | cancel`. No pandas: a list of dicts is what `pandas.DataFrame` takes, if wanted.

use crate::detector::Detector;
use crate::errors::error;
use db::{Database, Value};
use orchestrator::interaction::Progress;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use std::path::{Path, PathBuf};

/// What `submit` was given.
enum Spec {
    File(PathBuf),
    Text(String),
}

/// A results database, named as the CLI's `--db` names it.
#[pyclass(module = "evovis", name = "Results", frozen)]
pub struct Results {
    /// Where it is, as given.
    #[pyo3(get)]
    location: String,
}

impl Results {
    fn read_only(&self) -> PyResult<Database> {
        Database::open_read_only(&self.location).map_err(error)
    }
    fn writable(&self) -> PyResult<Database> {
        Database::open(&self.location).map_err(error)
    }

    /// A user's statement, ended by the database after `time_limit` seconds (`None` or 0:
    /// none), with the GIL released.
    fn run(&self, py: Python<'_>, sql: &str, time_limit: Option<f64>) -> PyResult<db::Table> {
        let secs = time_limit.unwrap_or(0.0);
        let limit = std::time::Duration::try_from_secs_f64(secs).map_err(|_| {
            pyo3::exceptions::PyValueError::new_err(format!(
                "time_limit={secs}: give seconds, 0 or more (0 or None: no limit)"
            ))
        })?;
        py.detach(|| {
            self.read_only().and_then(|d| {
                d.query_limited(sql, usize::MAX, limit)
                    .map(|(table, _)| table)
                    .map_err(error)
            })
        })
    }
}

/// Seconds after which a query is ended unless told otherwise (as `evovis query`'s).
const DEFAULT_TIME_LIMIT: f64 = 60.0;

fn value<'py>(py: Python<'py>, v: &Value) -> PyResult<Bound<'py, PyAny>> {
    Ok(match v {
        Value::Null => py.None().into_bound(py),
        Value::Integer(i) => i.into_pyobject(py)?.into_any(),
        Value::Real(r) => r.into_pyobject(py)?.into_any(),
        Value::Text(t) => t.into_pyobject(py)?.into_any(),
        Value::Bytes(b) => pyo3::types::PyBytes::new(py, b).into_any(),
    })
}

fn job_dict<'py>(py: Python<'py>, j: &db::Job) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("id", j.id)?;
    d.set_item("experiment", j.experiment_id)?;
    d.set_item("state", j.state.as_str())?;
    d.set_item("attempts", j.attempts)?;
    d.set_item("max_attempts", j.max_attempts)?;
    d.set_item("label", &j.label)?;
    d.set_item("scene", &j.scene)?;
    d.set_item("strategy", &j.strategy)?;
    d.set_item("labels", &j.label_source)?;
    d.set_item("seed", j.seed)?;
    d.set_item("lease_owner", &j.lease_owner)?;
    d.set_item("error", &j.error)?;
    d.set_item("created_at", j.created_at)?;
    d.set_item("finished_at", j.finished_at)?;
    let progress = Progress::of(j).ok().flatten();
    d.set_item("step", progress.as_ref().map(|p| p.step))?;
    d.set_item(
        "validation_mcc",
        progress.as_ref().map(|p| p.validation_mcc.clone()),
    )?;
    Ok(d)
}

#[pymethods]
impl Results {
    /// Opens the database at `db` (a SQLite file, `sqlite://…` or `postgres://…`). A SQLite
    /// file that does not exist is an error unless `create=True` (then `submit` makes it).
    #[new]
    #[pyo3(signature = (db, *, create = false))]
    fn new(py: Python<'_>, db: String, create: bool) -> PyResult<Results> {
        let file = !db.contains("://");
        if file && !create && !Path::new(&db).exists() {
            return Err(error(anyhow::anyhow!(
                "{db}: no results database here (run `evovis submit` or `evovis run` first, or pass create=True)"
            )));
        }
        if file && create {
            if let Some(dir) = Path::new(&db)
                .parent()
                .filter(|d| !d.as_os_str().is_empty())
            {
                std::fs::create_dir_all(dir)
                    .map_err(|e| error(anyhow::anyhow!("{}: cannot create: {e}", dir.display())))?;
            }
        }
        let results = Results { location: db };
        // Opened once now, so a wrong address or an unreadable file is said here, not later.
        py.detach(|| {
            if create {
                results.writable().map(|_| ())
            } else {
                results.read_only().map(|_| ())
            }
        })?;
        Ok(results)
    }

    /// One read-only SQL statement (as `evovis query`; views `job_results`, `action_gains`),
    /// its rows as dicts by column name. The database ends it after `time_limit` seconds
    /// (`None` or 0: no limit), as `evovis query --time-limit` does.
    #[pyo3(signature = (sql, *, time_limit = Some(DEFAULT_TIME_LIMIT)))]
    fn query<'py>(
        &self,
        py: Python<'py>,
        sql: &str,
        time_limit: Option<f64>,
    ) -> PyResult<Bound<'py, PyList>> {
        let table = self.run(py, sql, time_limit)?;
        let rows = PyList::empty(py);
        for r in &table.rows {
            let d = PyDict::new(py);
            for (c, v) in table.columns.iter().zip(r) {
                d.set_item(c, value(py, v)?)?;
            }
            rows.append(d)?;
        }
        Ok(rows)
    }

    /// The same as `query`, by column: a dict of NumPy arrays, `int64` where every value is
    /// an integer, `float64` where every value is a number (NULL as NaN), otherwise an
    /// `object` array of the values.
    #[pyo3(signature = (sql, *, time_limit = Some(DEFAULT_TIME_LIMIT)))]
    fn columns<'py>(
        &self,
        py: Python<'py>,
        sql: &str,
        time_limit: Option<f64>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let table = self.run(py, sql, time_limit)?;
        let out = PyDict::new(py);
        let numpy = py.import("numpy")?;
        for (k, c) in table.columns.iter().enumerate() {
            let cells: Vec<&Value> = table.rows.iter().map(|r| &r[k]).collect();
            let ints = cells.iter().all(|v| matches!(v, Value::Integer(_)));
            let numbers = cells
                .iter()
                .all(|v| matches!(v, Value::Integer(_) | Value::Real(_) | Value::Null));
            let column: Bound<'py, PyAny> = if ints {
                numpy::PyArray1::from_iter(
                    py,
                    cells.iter().map(|v| match v {
                        Value::Integer(i) => *i,
                        _ => 0,
                    }),
                )
                .into_any()
            } else if numbers && !cells.is_empty() {
                numpy::PyArray1::from_iter(
                    py,
                    cells.iter().map(|v| match v {
                        Value::Integer(i) => *i as f64,
                        Value::Real(r) => *r,
                        _ => f64::NAN,
                    }),
                )
                .into_any()
            } else {
                let values = cells
                    .iter()
                    .map(|v| value(py, v))
                    .collect::<PyResult<Vec<_>>>()?;
                let kwargs = PyDict::new(py);
                kwargs.set_item("dtype", "object")?;
                numpy.call_method("array", (PyList::new(py, values)?,), Some(&kwargs))?
            };
            out.set_item(c, column)?;
        }
        Ok(out)
    }

    /// Every job (as `evovis status`): id, experiment, state, attempts, label, step, validation
    /// MCC per target, error; or, given `job`, that job with its `actions` (step, action,
    /// succeeded, gain, detail).
    #[pyo3(signature = (job = None))]
    fn status<'py>(&self, py: Python<'py>, job: Option<i64>) -> PyResult<Bound<'py, PyAny>> {
        let database = py.detach(|| self.read_only())?;
        let Some(id) = job else {
            let jobs = py.detach(|| database.jobs()).map_err(error)?;
            let list = PyList::empty(py);
            for j in &jobs {
                list.append(job_dict(py, j)?)?;
            }
            return Ok(list.into_any());
        };
        let (j, actions) = py
            .detach(|| Ok::<_, db::DbError>((database.job(id)?, database.actions(id)?)))
            .map_err(error)?;
        let d = job_dict(py, &j)?;
        let progress = Progress::of(&j).ok().flatten();
        let list = PyList::empty(py);
        for a in &actions {
            let row = PyDict::new(py);
            row.set_item("step", a.step)?;
            row.set_item("action", &a.name)?;
            row.set_item("kind", a.kind.name())?;
            row.set_item("succeeded", a.succeeded)?;
            let gain = progress
                .as_ref()
                .filter(|_| a.step > 0)
                .and_then(|p| p.history.get(a.step as usize - 1))
                .map(|(_, g)| *g);
            row.set_item("gain", gain)?;
            row.set_item("target_moved", a.target_moved)?;
            row.set_item("frames", a.frames)?;
            row.set_item("detail", &a.detail)?;
            list.append(row)?;
        }
        d.set_item("actions", list)?;
        Ok(d.into_any())
    }

    /// Queues an experiment spec's jobs (as `evovis submit`): `spec` is a spec file's path, or
    /// the spec's TOML text (its scene and repertoire files then relative to the working
    /// folder); `sweep` as the CLI's `--sweep` (`["seed=1,2,3"]`). Returns the experiment's
    /// id and its jobs'. A scene whose own MJCF reads files (meshes, textures) sends them to
    /// `store` (a folder or s3://…, the workers' `--store`), as `evovis submit --store` does.
    #[pyo3(signature = (spec, *, sweep = Vec::new(), store = None))]
    fn submit<'py>(
        &self,
        py: Python<'py>,
        spec: &Bound<'py, PyAny>,
        sweep: Vec<String>,
        store: Option<String>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let spec = if spec.is_instance_of::<pyo3::types::PyString>() {
            let text: String = spec.extract()?;
            // TOML text has a line break or an `=`; a path to a spec has neither.
            if text.contains('\n') || text.contains('=') {
                Spec::Text(text)
            } else {
                Spec::File(PathBuf::from(text))
            }
        } else {
            Spec::File(spec.extract::<PathBuf>()?)
        };
        let submitted = py
            .detach(|| -> anyhow::Result<_> {
                let database = Database::open(&self.location)?;
                match (&spec, &store) {
                    (Spec::File(path), Some(store)) => {
                        orchestrator::queue::submit_with_store(&database, store, path, &sweep)
                    }
                    (Spec::File(path), None) => {
                        orchestrator::queue::submit(&database, path, &sweep)
                    }
                    (Spec::Text(text), _) => orchestrator::queue::submit_text(
                        &database,
                        store.as_deref(),
                        text,
                        "the spec",
                        Path::new("."),
                        &sweep,
                    ),
                }
            })
            .map_err(error)?;
        let d = PyDict::new(py);
        d.set_item("experiment", submitted.experiment)?;
        d.set_item("jobs", submitted.jobs)?;
        Ok(d)
    }

    /// Cancels a job (as `evovis cancel`): a queued one never starts, a running one stops at
    /// its next write. Returns what the job was (`queued`, `running`), or, if it had already
    /// ended, `already done` (or failed, cancelled).
    fn cancel(&self, py: Python<'_>, job: i64) -> PyResult<String> {
        let outcome = py.detach(|| {
            let database = self.writable()?;
            orchestrator::queue::cancel(&database, job).map_err(error)
        })?;
        Ok(match outcome {
            orchestrator::queue::Cancelled::Now(was) => was.to_string(),
            orchestrator::queue::Cancelled::AlreadyEnded(was) => format!("already {was}"),
        })
    }

    /// A detector a job stored (its id in the `detectors` table), as `evovis export ID` reads it.
    fn detector(&self, py: Python<'_>, id: i64) -> PyResult<Detector> {
        let stored = py.detach(|| self.read_only()?.detector(id).map_err(error))?;
        let file = cgp::EvolvedDetector::from_json(&stored.genome).map_err(|e| {
            error(anyhow::Error::new(e).context(format!("detector {id} in the database")))
        })?;
        Ok(Detector {
            inner: detectors::EvolvedCgp::new(stored.target, file),
            run: None,
        })
    }

    fn __repr__(&self) -> String {
        format!("<evovis.Results {:?}>", self.location)
    }
}
