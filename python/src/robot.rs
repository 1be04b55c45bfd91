//! `Robot`: a model loaded from a preset, URDF or DH table; kinematics on numpy arrays.

#[allow(unused_imports)]
use super::*;

/// A robot model: a preset, a URDF file or a DH table, cut to a chain.
#[pyclass(module = "pursuit._native")]
pub(crate) struct Robot {
    pub(crate) model: Model,
    /// The kinematics workspace, reused by every call.
    data: Data,
}

#[pymethods]
impl Robot {
    /// Load `spec` (as the CLI's ROBOT): a preset name (`kr30-3`, `kr30-3-transport`), a URDF
    /// path or a DH TOML path; `tip` the chain's tip link (URDF), `lock` {joint: value} held
    /// fixed, `tool` the tool offset from the tip: (x, y, z[, roll, pitch, yaw]) [m, rad],
    /// `base` the chain's base link (URDF; default the root).
    #[staticmethod]
    #[pyo3(signature = (spec, tip=None, lock=None, tool=None, base=None))]
    fn load(
        spec: &str,
        tip: Option<String>,
        lock: Option<std::collections::BTreeMap<String, f64>>,
        tool: Option<Vec<f64>>,
        base: Option<String>,
    ) -> PyResult<Robot> {
        let mut chain = ChainSpec {
            base,
            tip,
            ..ChainSpec::default()
        };
        if let Some(t) = tool {
            if (t.len() != 3 && t.len() != 6) || t.iter().any(|x| !x.is_finite()) {
                return Err(err(format!(
                    "tool: expected 3 or 6 finite values (x, y, z[, roll, pitch, yaw]), got {t:?}"
                )));
            }
            let rpy = if t.len() == 6 {
                [t[3], t[4], t[5]]
            } else {
                [0.0; 3]
            };
            chain.tip_from_tool = Some(iso_from_xyz_rpy([t[0], t[1], t[2]], rpy));
        }
        for (name, value) in lock.unwrap_or_default() {
            if !value.is_finite() {
                return Err(err(format!("lock: {name} = {value} is not finite")));
            }
            chain.locked.push(LockedJoint { name, value });
        }
        let model = Model::load(spec, &chain).map_err(err)?;
        let data = Data::new(&model);
        Ok(Robot { model, data })
    }

    /// Number of movable joints.
    #[getter]
    fn dof(&self) -> usize {
        self.model.nq()
    }

    /// Model name.
    #[getter]
    fn name(&self) -> String {
        self.model.name.clone()
    }

    /// The movable joints' names, in chain order.
    #[getter]
    fn joint_names(&self) -> Vec<String> {
        self.model.joints().iter().map(|j| j.name.clone()).collect()
    }

    /// {"position": (n, 2) [lower, upper] (±inf: none), "velocity": (n,), "acceleration":
    /// (n,)} (inf: none) in rad, rad/s, rad/s² (m, m/s, m/s² for prismatic joints).
    #[getter]
    fn limits<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let j = self.model.joints();
        let n = j.len();
        let mut pos = Array2::<f64>::zeros((n, 2));
        for (i, jt) in j.iter().enumerate() {
            let [lo, hi] = jt
                .position_limits
                .unwrap_or([f64::NEG_INFINITY, f64::INFINITY]);
            pos[[i, 0]] = lo;
            pos[[i, 1]] = hi;
        }
        let vel = Array1::from_iter(j.iter().map(|x| x.max_velocity.unwrap_or(f64::INFINITY)));
        let acc = Array1::from_iter(
            j.iter()
                .map(|x| x.max_acceleration.unwrap_or(f64::INFINITY)),
        );
        let d = PyDict::new(py);
        d.set_item("position", pos.into_pyarray(py))?;
        d.set_item("velocity", vel.into_pyarray(py))?;
        d.set_item("acceleration", acc.into_pyarray(py))?;
        Ok(d)
    }

    /// The tool pose (4, 4) `base_from_tool`, J (6, n) and J̇ (6, n) (rows vx vy vz wx wy wz,
    /// base axes, at the tool point), as `pursuit kinematics --json`.
    #[pyo3(signature = (q, qd=None))]
    #[allow(clippy::type_complexity)]
    fn kinematics<'py>(
        &mut self,
        py: Python<'py>,
        q: PyArrayLike1<'py, f64, AllowTypeChange>,
        qd: Option<PyArrayLike1<'py, f64, AllowTypeChange>>,
    ) -> PyResult<(
        Bound<'py, PyArray2<f64>>,
        Bound<'py, PyArray2<f64>>,
        Bound<'py, PyArray2<f64>>,
    )> {
        let n = self.model.nq();
        let q = vec_of(&q, "q", n)?;
        let qd = match qd {
            Some(v) => vec_of(&v, "qd", n)?,
            None => vec![0.0; n],
        };
        let data = &mut self.data;
        kinematics(&self.model, data, &q, &qd).map_err(err)?;
        let t = data.world_from_tool().to_homogeneous();
        let pose = Array2::from_shape_fn((4, 4), |(r, c)| t[(r, c)]);
        let j = Array2::from_shape_fn((6, n), |(r, c)| data.jacobian()[(r, c)]);
        let jd = Array2::from_shape_fn((6, n), |(r, c)| data.jacobian_dot()[(r, c)]);
        Ok((
            pose.into_pyarray(py),
            j.into_pyarray(py),
            jd.into_pyarray(py),
        ))
    }

    fn __repr__(&self) -> String {
        format!(
            "Robot({:?}, dof={}, base={:?})",
            self.model.name,
            self.model.nq(),
            self.model.base_link
        )
    }
}
