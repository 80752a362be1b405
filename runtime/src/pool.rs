//! A pool of prepared per-call state (tract states, ORT sessions), reused across requests.

use std::ops::{Deref, DerefMut};
use std::sync::Mutex;

type Factory<T, E> = Box<dyn Fn() -> Result<T, E> + Send + Sync>;

/// Items are taken for one call and come back when the guard drops; when none is free a new one
/// is made with the factory (and joins the pool afterwards).
pub struct Pool<T, E> {
    items: Mutex<Vec<T>>,
    factory: Factory<T, E>,
}

impl<T, E> Pool<T, E> {
    /// A pool with `prepared` items made now.
    pub fn new(prepared: usize, factory: impl Fn() -> Result<T, E> + Send + Sync + 'static) -> Result<Self, E> {
        let mut items = Vec::with_capacity(prepared);
        for _ in 0..prepared {
            items.push(factory()?);
        }
        Ok(Pool {
            items: Mutex::new(items),
            factory: Box::new(factory),
        })
    }

    pub fn take(&self) -> Result<PoolGuard<'_, T, E>, E> {
        let item = self.items.lock().unwrap_or_else(|p| p.into_inner()).pop();
        let item = match item {
            Some(i) => i,
            None => (self.factory)()?,
        };
        Ok(PoolGuard {
            pool: self,
            item: Some(item),
        })
    }

    /// Items currently free.
    pub fn free(&self) -> usize {
        self.items.lock().unwrap_or_else(|p| p.into_inner()).len()
    }
}

pub struct PoolGuard<'a, T, E> {
    pool: &'a Pool<T, E>,
    item: Option<T>,
}

impl<T, E> Deref for PoolGuard<'_, T, E> {
    type Target = T;
    fn deref(&self) -> &T {
        self.item.as_ref().expect("present until drop")
    }
}

impl<T, E> DerefMut for PoolGuard<'_, T, E> {
    fn deref_mut(&mut self) -> &mut T {
        self.item.as_mut().expect("present until drop")
    }
}

impl<T, E> Drop for PoolGuard<'_, T, E> {
    fn drop(&mut self) {
        if let Some(item) = self.item.take() {
            self.pool.items.lock().unwrap_or_else(|p| p.into_inner()).push(item);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::{AtomicUsize, Ordering};
    use std::sync::Arc;

    #[test]
    fn items_are_reused() {
        let made = Arc::new(AtomicUsize::new(0));
        let m = made.clone();
        let pool: Pool<usize, ()> = Pool::new(1, move || Ok(m.fetch_add(1, Ordering::SeqCst))).unwrap();
        {
            let a = pool.take().unwrap();
            assert_eq!(*a, 0);
            let b = pool.take().unwrap();
            assert_eq!(*b, 1);
        }
        assert_eq!(pool.free(), 2);
        let _c = pool.take().unwrap();
        assert_eq!(made.load(Ordering::SeqCst), 2);
    }
}
